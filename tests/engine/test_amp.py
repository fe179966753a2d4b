"""Mixed precision: ``optim_wrapper.amp`` autocasts the training step on CPU (bfloat16) and CUDA."""
import pytest
import torch
import toy_components  # noqa: F401  (registers the toy task; pytest puts this folder on sys.path)
from test_resume import final_weights, toy_cfg

from dort_plugin import cli
from dort_plugin.engine.amp import amp_dtype
from dort_plugin.engine.checkpoint import load_checkpoint
from dort_plugin.engine.runner import Runner
from dort_plugin.registry import MODELS
from registry import ConfigError

CPU, CUDA = torch.device("cpu"), torch.device("cuda")  # only the type is read: no GPU needed


@MODELS.register_module(force=True)
class DtypeRecordingRegressor(toy_components.ToyRegressor):
    """The toy regressor, noting the dtype its first layer computes in at each training step."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.dtypes = []

    def loss(self, batch, feats=None):
        self.dtypes.append(self.net[0](batch["x"]).dtype)
        return super().loss(batch, feats)


@pytest.mark.parametrize("optim, device, expected", [
    (dict(), CPU, None),
    (dict(amp=False, amp_dtype="bfloat16"), CPU, None),
    (dict(amp=True), CPU, torch.bfloat16),
    (dict(amp=True), CUDA, torch.float16),
    (dict(amp=True, amp_dtype="bfloat16"), CUDA, torch.bfloat16),
    (dict(amp=True, amp_dtype="bfloat16"), CPU, torch.bfloat16),
])
def test_the_autocast_dtype_follows_the_config_and_the_device(optim, device, expected):
    assert amp_dtype(optim, device) == expected


@pytest.mark.parametrize("optim, device, words", [
    (dict(amp="yes"), CPU, "optim_wrapper.amp must be True or False"),
    (dict(amp=True, amp_dtype="fp8"), CPU, "optim_wrapper.amp_dtype must be one of"),
    (dict(amp=True, amp_dtype="float16"), CPU, "'float16' on the CPU"),
    (dict(amp=True), torch.device("meta"), "no autocast for device 'meta'"),
])
def test_bad_amp_settings_name_the_key(optim, device, words):
    with pytest.raises(ConfigError, match=words):
        amp_dtype(optim, device)


def amp_cfg(work_dir, **extra):
    cfg = toy_cfg(work_dir, **extra)
    cfg["optim_wrapper"] = dict(cfg["optim_wrapper"], amp=True)
    return cfg


def test_cpu_amp_trains_in_bfloat16_with_float32_weights_and_no_scaler(tmp_path):
    cfg = amp_cfg(tmp_path / "amp", model=dict(type="DtypeRecordingRegressor"))
    runner = Runner(cfg, device="cpu", progress=False)
    runner.train()
    assert runner.scaler is None
    assert runner.model.dtypes and set(runner.model.dtypes) == {torch.bfloat16}
    assert all(p.dtype == torch.float32 for p in runner.model.parameters())   # float32 master weights
    assert not torch.is_autocast_enabled("cpu")                               # nothing leaks past a step
    assert runner.model.net[0](torch.ones(1, 4)).dtype == torch.float32        # inference stays float32

    plain = Runner(toy_cfg(tmp_path / "fp32", model=dict(type="DtypeRecordingRegressor")), device="cpu",
                   progress=False)
    plain.train()
    assert set(plain.model.dtypes) == {torch.float32}
    # The same run in bfloat16: other last bits, the same solution to bfloat16's precision.
    amp_w, fp32_w = final_weights(tmp_path / "amp"), final_weights(tmp_path / "fp32")
    assert any(not torch.equal(amp_w[k], fp32_w[k]) for k in amp_w)
    for k in amp_w:
        torch.testing.assert_close(amp_w[k], fp32_w[k], atol=0.05, rtol=0.05)


def test_an_interrupted_cpu_amp_run_resumes_exactly(tmp_path):
    Runner(amp_cfg(tmp_path / "full"), device="cpu", progress=False).train()
    cut = amp_cfg(tmp_path / "cut", custom_hooks=[dict(type="InterruptAtIter", at=5)])
    with pytest.raises(KeyboardInterrupt):
        Runner(cut, device="cpu", progress=False).train()
    assert load_checkpoint(tmp_path / "cut" / "latest.pth")["meta"]["iter"] == 5
    Runner(amp_cfg(tmp_path / "cut"), device="cpu", resume=True, progress=False).train()
    full, resumed = final_weights(tmp_path / "full"), final_weights(tmp_path / "cut")
    for k in full:
        assert torch.equal(full[k], resumed[k]), k


def test_dort_train_amp_sets_the_option(tmp_path, monkeypatch):
    (tmp_path / "toy.py").write_text(
        "custom_imports = dict(imports=['toy_components'])\n"
        "model = dict(type='ToyRegressor')\n"
        "train_dataloader = dict(batch_size=2, num_workers=0, dataset=dict(type='ToyRegressionDataset'))\n"
        "optim_wrapper = dict(optimizer=dict(type='AdamW', lr=1e-2))\n"
        "train_cfg = dict(max_epochs=1)\n")
    seen = []
    monkeypatch.setattr(Runner, "train", lambda self: seen.append(self.cfg["optim_wrapper"]))
    assert cli.main(["train", str(tmp_path / "toy.py"), "--work-dir", str(tmp_path / "w"), "--amp",
                     "--device", "cpu", "--no-progress"]) == 0
    assert seen[0]["amp"] is True and seen[0]["optimizer"]["lr"] == 1e-2


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a GPU")
def test_cuda_amp_trains_in_float16_with_a_grad_scaler(tmp_path):
    runner = Runner(amp_cfg(tmp_path, model=dict(type="DtypeRecordingRegressor")), device="cuda", progress=False)
    runner.train()
    assert isinstance(runner.scaler, torch.amp.GradScaler)
    assert set(runner.model.dtypes) == {torch.float16}
    assert load_checkpoint(tmp_path / "latest.pth")["scaler"]  # the scale is saved, so a resume keeps it
