"""Checkpoints when things go wrong: a kill during a write, SIGTERM, foreign or weights-only files,
retention (``max_keep_ckpts``) and number-typed config entries."""
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import toy_components  # noqa: F401  (registers the toy task; pytest puts this folder on sys.path)
from test_resume import final_weights, toy_cfg

from dort_plugin.engine.checkpoint import load_checkpoint
from dort_plugin.engine.runner import Runner, TrainingInterrupted
from registry import ConfigError

HERE = Path(__file__).parent
ROOT = HERE.parents[1]


def assert_same_weights(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def interrupted_run(work_dir, at):
    cfg = toy_cfg(work_dir, custom_hooks=[dict(type="InterruptAtIter", at=at)])
    with pytest.raises(KeyboardInterrupt):
        Runner(cfg, progress=False).train()


def test_resume_falls_back_to_the_newest_intact_checkpoint_and_cleans_temporaries(tmp_path, capsys):
    Runner(toy_cfg(tmp_path / "full"), progress=False).train()
    cut = tmp_path / "cut"
    interrupted_run(cut, at=8)  # writes epoch_1.pth, then iter_8.pth and latest.pth
    # A SIGKILL during the write of latest.pth: no latest.pth, a half-written temporary beside it.
    (cut / "latest.pth").unlink()
    stale = cut / ".latest.pth.k1ll3d.tmp"
    stale.write_bytes(b"PK\x03\x04 half a checkpoint")
    Runner(toy_cfg(cut), resume=True, progress=False).train()
    assert not stale.exists() and not list(cut.glob(".*.tmp"))
    assert load_checkpoint(cut / "latest.pth")["meta"]["iter"] == 18
    assert_same_weights(final_weights(tmp_path / "full"), final_weights(cut))


def test_resume_skips_a_newer_unreadable_checkpoint_and_says_so(tmp_path, capsys):
    interrupted_run(tmp_path, at=8)
    newest = tmp_path / "iter_9.pth"
    newest.write_bytes(b"not a checkpoint")  # newer than every other file
    os.utime(newest, ns=(10**19, 10**19))
    runner = Runner(toy_cfg(tmp_path), resume=True, progress=False)
    runner.train()
    out = capsys.readouterr().out
    assert "skipped newer unusable checkpoints (iter_9.pth: cannot load checkpoint" in out
    assert "resuming from" in out and "latest.pth" in out


def test_resume_of_an_empty_work_dir_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match=f"no checkpoint to resume from in {tmp_path}"):
        Runner(toy_cfg(tmp_path), resume=True, progress=False).train()


def test_resume_from_a_weights_only_file_names_the_missing_keys(tmp_path):
    Runner(toy_cfg(tmp_path / "a"), progress=False).train()
    weights = tmp_path / "weights.pth"
    torch.save({"state_dict": final_weights(tmp_path / "a")}, weights)
    with pytest.raises(ValueError, match=r"weights.pth: not a training checkpoint, it lacks 'meta', "
                                         r"'optimizer', 'rng'.*load_from"):
        Runner(toy_cfg(tmp_path / "b"), resume=str(weights), progress=False).train()


def test_load_from_another_model_fails_and_a_partial_match_warns_with_counts(tmp_path, capsys):
    foreign = tmp_path / "foreign.pth"
    torch.save({"state_dict": {"backbone.conv1.weight": torch.zeros(3)}}, foreign)
    match = r"foreign.pth: none of its 1 keys matches the 4 keys of the model ToyRegressor"
    with pytest.raises(ValueError, match=match):
        Runner(toy_cfg(tmp_path, load_from=str(foreign)), progress=False)

    Runner(toy_cfg(tmp_path / "a", train_cfg=dict(max_epochs=1)), progress=False).train()
    weights = final_weights(tmp_path / "a")
    partial = dict(weights)
    partial["net.3.weight"] = torch.zeros(2, 16)  # another shape
    partial.pop("net.3.bias")
    partial["extra.weight"] = torch.zeros(1)
    path = tmp_path / "partial.pth"
    torch.save(partial, path)
    runner = Runner(toy_cfg(tmp_path / "b", load_from=str(path)), progress=False)
    assert ("load_from " + str(path) + ": loaded 2 of the model's 4 keys; 1 missing, 1 unexpected, "
            "1 of another shape (e.g. net.3.weight)") in capsys.readouterr().out
    loaded = runner.model.state_dict()
    assert torch.equal(loaded["net.0.weight"], weights["net.0.weight"])
    assert torch.equal(loaded["net.0.bias"], weights["net.0.bias"])


def test_sigterm_saves_a_checkpoint_raises_and_the_run_resumes_exactly(tmp_path):
    Runner(toy_cfg(tmp_path / "full"), progress=False).train()
    cut = tmp_path / "cut"
    runner = Runner(toy_cfg(cut, custom_hooks=[dict(type="SignalAtIter", at=5)]), progress=False)
    with pytest.raises(TrainingInterrupted) as info:
        runner.train()
    assert info.value.signum == signal.SIGTERM and info.value.checkpoint == cut / "iter_5.pth"
    assert load_checkpoint(cut / "latest.pth")["meta"]["iter"] == 5
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is given back
    Runner(toy_cfg(cut), resume=True, progress=False).train()
    assert_same_weights(final_weights(tmp_path / "full"), final_weights(cut))


TOY_CONFIG = """
custom_imports = dict(imports=['toy_components'])
model = dict(type='ToyRegressor')
train_dataloader = dict(batch_size=2, num_workers=0, sampler=dict(type='DefaultSampler', shuffle=True),
                        dataset=dict(type='ToyRegressionDataset'))
optim_wrapper = dict(optimizer=dict(type='AdamW', lr=1e-2))
train_cfg = dict(max_epochs=2)
custom_hooks = [dict(type='SignalAtIter', at=3)]
"""


def test_dort_train_reports_a_sigterm_as_an_interruption_with_a_non_zero_exit(tmp_path):
    cfg = tmp_path / "toy.py"
    cfg.write_text(TOY_CONFIG)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), str(ROOT), os.environ.get("PYTHONPATH", "")]),
               OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-m", "dort_plugin.cli", "train", str(cfg), "--work-dir",
                           str(tmp_path / "work"), "--no-progress"], env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, proc.stderr
    assert "training finished" not in proc.stdout
    assert (f"interrupted by SIGTERM at iteration 3: checkpoint saved to {tmp_path / 'work' / 'iter_3.pth'}; "
            f"continue with `dort train {cfg} --work-dir {tmp_path / 'work'} --resume`") in proc.stderr
    assert "Traceback" not in proc.stderr


def test_max_keep_ckpts_keeps_the_newest(tmp_path):
    cfg = toy_cfg(tmp_path, train_cfg=dict(max_epochs=4),
                  default_hooks=dict(checkpoint=dict(interval=1, interval_iters=2, max_keep_ckpts=2)))
    Runner(cfg, progress=False).train()
    kept = sorted(p.name for p in tmp_path.glob("*.pth"))
    assert kept == ["epoch_4.pth", "iter_22.pth", "latest.pth"]  # iter_N every 2 of 6 iterations
    assert load_checkpoint(tmp_path / "epoch_4.pth")["meta"]["epoch"] == 4


@pytest.mark.parametrize("section, key, value, message", [
    ("train_cfg", "max_epochs", "abc", "train_cfg.max_epochs must be an integer, got 'abc'"),
    ("train_cfg", "max_epochs", 0, "train_cfg.max_epochs must be at least 1, got 0"),
    ("train_cfg", "max_epochs", True, "train_cfg.max_epochs must be an integer, got True"),
    ("train_cfg", "max_epochs", 2.5, "train_cfg.max_epochs must be an integer, got 2.5"),
    ("train_cfg", "max_iters", -3, "train_cfg.max_iters must be at least 1, got -3"),
    ("train_cfg", "max_minutes", "1h", "train_cfg.max_minutes must be a finite number or None, got '1h'"),
    ("train_cfg", "max_minutes", 0, "train_cfg.max_minutes must be greater than 0, got 0"),
    ("train_cfg", "val_interval", "2", "train_cfg.val_interval must be an integer or None, got '2'"),
    ("checkpoint", "interval", 0, "default_hooks.checkpoint.interval must be at least 1, got 0"),
    ("checkpoint", "max_keep_ckpts", 0, "default_hooks.checkpoint.max_keep_ckpts must be -1 (keep all) or at least 1"),
    ("logger", "interval", "10", "default_hooks.logger.interval must be an integer, got '10'"),
    ("train_dataloader", "batch_size", 0, "train_dataloader.batch_size must be at least 1, got 0"),
])
def test_number_typed_entries_name_the_key(tmp_path, section, key, value, message):
    cfg = toy_cfg(tmp_path)
    if section in ("checkpoint", "logger"):
        cfg["default_hooks"] = dict(cfg["default_hooks"], **{section: {key: value}})
    else:
        cfg[section] = dict(cfg[section], **{key: value})
    with pytest.raises(ConfigError) as info:
        Runner(cfg, progress=False).train()
    assert message in str(info.value)
    assert not list(tmp_path.glob("*.pth"))  # nothing was claimed
