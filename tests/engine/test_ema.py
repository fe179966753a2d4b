"""EMAHook: checkpoints hold the moving average of the weights, and resume exactly."""
import pytest
import torch
from test_resume import toy_cfg

from dort_plugin.engine.checkpoint import load_checkpoint
from dort_plugin.engine.ema import EMAHook
from dort_plugin.engine.hooks import Hook
from dort_plugin.engine.runner import Runner
from dort_plugin.registry import HOOKS


@HOOKS.register_module(force=True)
class RecordWeights(Hook):
    """Keeps the trainable weights before the run and after every iteration."""

    history = []

    def before_run(self, runner):
        RecordWeights.history = [{n: p.detach().clone() for n, p in runner.model.named_parameters()}]

    def after_train_iter(self, runner, batch_idx, data_batch=None, outputs=None):
        RecordWeights.history.append({n: p.detach().clone() for n, p in runner.model.named_parameters()})


def test_the_checkpoint_holds_the_average_and_the_raw_weights(tmp_path):
    cfg = toy_cfg(tmp_path, train_cfg=dict(max_epochs=1),
                  custom_hooks=[dict(type="EMAHook", momentum=0.3), dict(type="RecordWeights")])
    runner = Runner(cfg, progress=False)
    runner.train()
    history = RecordWeights.history
    assert len(history) == 7  # the initial weights and 6 iterations (12 samples, batch 2)
    saved = load_checkpoint(tmp_path / "latest.pth")
    for name, last in history[-1].items():
        expected = history[0][name].clone()
        for weights in history[1:]:
            expected = 0.7 * expected + 0.3 * weights[name]
        torch.testing.assert_close(saved["state_dict"][name], expected, rtol=1e-6, atol=1e-7)
        assert torch.equal(saved["ema_hook"]["raw"][name], last)
        assert not torch.allclose(expected, last)  # the average is not the last iterate


def test_an_interrupted_run_with_ema_resumes_exactly(tmp_path):
    hooks = [dict(type="EMAHook", momentum=0.3)]
    Runner(toy_cfg(tmp_path / "full", custom_hooks=hooks), progress=False).train()
    cut = toy_cfg(tmp_path / "cut", custom_hooks=hooks + [dict(type="InterruptAtIter", at=8)])
    with pytest.raises(KeyboardInterrupt):
        Runner(cut, progress=False).train()
    Runner(toy_cfg(tmp_path / "cut", custom_hooks=hooks), resume=True, progress=False).train()
    full, resumed = load_checkpoint(tmp_path / "full" / "latest.pth"), load_checkpoint(tmp_path / "cut" / "latest.pth")
    for name in full["state_dict"]:
        assert torch.equal(full["state_dict"][name], resumed["state_dict"][name]), name
    for name in full["ema_hook"]["raw"]:
        assert torch.equal(full["ema_hook"]["raw"][name], resumed["ema_hook"]["raw"][name]), name


def test_resuming_a_run_saved_without_ema_says_so(tmp_path):
    Runner(toy_cfg(tmp_path, train_cfg=dict(max_epochs=1)), progress=False).train()
    cfg = toy_cfg(tmp_path, train_cfg=dict(max_epochs=2), custom_hooks=[dict(type="EMAHook", momentum=0.3)])
    with pytest.raises(KeyError, match="saved without EMAHook"):
        Runner(cfg, resume=True, progress=False).train()


def test_momentum_outside_the_unit_interval_is_refused():
    with pytest.raises(ValueError, match="momentum must be in"):
        EMAHook(momentum=0.0)
