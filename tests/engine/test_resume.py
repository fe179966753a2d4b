"""Killing a run mid-epoch and resuming gives the same final weights as an uninterrupted run."""
import os

import numpy as np
import pytest
import torch
import toy_components  # noqa: F401  (registers the toy task; pytest puts this folder on sys.path)

from dort_plugin.engine.checkpoint import load_checkpoint
from dort_plugin.engine.runner import Runner
from dort_plugin.registry import DATASETS


def toy_cfg(work_dir, **extra):
    cfg = dict(
        model=dict(type="ToyRegressor"),
        work_dir=str(work_dir),
        train_dataloader=dict(batch_size=2, num_workers=0, sampler=dict(type="DefaultSampler", shuffle=True),
                              dataset=dict(type="ToyRegressionDataset")),
        optim_wrapper=dict(optimizer=dict(type="AdamW", lr=1e-2, weight_decay=1e-2),
                           clip_grad=dict(max_norm=35, norm_type=2)),
        param_scheduler=[dict(type="LinearLR", start_factor=0.3, by_epoch=False, begin=0, end=4),
                         dict(type="MultiStepLR", by_epoch=True, milestones=[2], gamma=0.1)],
        train_cfg=dict(max_epochs=3),
        default_hooks=dict(checkpoint=dict(interval=1), logger=dict(interval=1)),
    )
    cfg.update(extra)
    return cfg


def final_weights(work_dir):
    return load_checkpoint(work_dir / "latest.pth")["state_dict"]


@pytest.mark.parametrize("interrupt_at", [5, 6, 8])  # mid-epoch 1, at an epoch boundary, mid-epoch 2
def test_interrupted_run_resumes_exactly(tmp_path, interrupt_at):
    Runner(toy_cfg(tmp_path / "full"), progress=False).train()

    cfg = toy_cfg(tmp_path / "cut", custom_hooks=[dict(type="InterruptAtIter", at=interrupt_at)])
    with pytest.raises(KeyboardInterrupt):
        Runner(cfg, progress=False).train()
    saved = load_checkpoint(tmp_path / "cut" / "latest.pth")
    assert saved["meta"]["iter"] == interrupt_at
    Runner(toy_cfg(tmp_path / "cut"), resume=True, progress=False).train()

    full, resumed = final_weights(tmp_path / "full"), final_weights(tmp_path / "cut")
    assert full.keys() == resumed.keys()
    for k in full:
        assert torch.equal(full[k], resumed[k]), k


def test_the_model_is_told_each_epoch_also_after_a_resume(tmp_path):
    runner = Runner(toy_cfg(tmp_path), progress=False)
    runner.train()
    assert runner.model.epochs_seen == [0, 1, 2]
    cfg = toy_cfg(tmp_path / "cut", custom_hooks=[dict(type="InterruptAtIter", at=8)])  # mid-epoch 2 of 3
    with pytest.raises(KeyboardInterrupt):
        Runner(cfg, progress=False).train()
    resumed = Runner(toy_cfg(tmp_path / "cut"), resume=True, progress=False)
    resumed.train()
    assert resumed.model.epochs_seen == [1, 2]


def test_checkpoints_are_written_per_epoch_and_load_safely(tmp_path):
    Runner(toy_cfg(tmp_path), progress=False).train()
    for e in (1, 2, 3):
        state = load_checkpoint(tmp_path / f"epoch_{e}.pth")  # weights_only=True inside
        assert state["meta"]["epoch"] == e
    assert not list(tmp_path.glob("*.tmp"))


def test_lr_schedule_follows_warmup_and_steps(tmp_path):
    runner = Runner(toy_cfg(tmp_path), progress=False)
    runner.train()
    import json
    lrs = {r["iter"]: r["lr"] for r in map(json.loads, open(tmp_path / "log.jsonl")) if r.get("event") == "train"}
    # 6 iterations per epoch; warm-up over the first 4 iterations, x0.1 from epoch index 2.
    assert lrs[1] == pytest.approx(1e-2 * 0.3)
    assert lrs[4] == pytest.approx(1e-2 * (0.3 + 0.7 * 3 / 4))
    assert lrs[6] == pytest.approx(1e-2)
    assert lrs[13] == pytest.approx(1e-3)


class WorkerNiceness(torch.utils.data.Dataset):
    """Each sample is the niceness of the process that loads it."""

    def __len__(self):
        return 2

    def __getitem__(self, index):
        return torch.tensor(os.nice(0))


def test_cpu_loader_workers_run_at_the_lowest_priority(tmp_path):
    DATASETS.register_module(module=WorkerNiceness, force=True)
    runner = Runner(toy_cfg(tmp_path), progress=False)
    parent = os.nice(0)
    for workers, expected in ((1, min(parent + 19, 19)), (0, parent)):  # the main process untouched
        loader = runner.build_dataloader(dict(batch_size=1, num_workers=workers,
                                              dataset=dict(type="WorkerNiceness")), train=False)
        assert [int(b) for b in loader] == [expected, expected]
    assert os.nice(0) == parent


class WorkerDraws(torch.utils.data.Dataset):
    """Each sample is (the pid of the process that loads it, one draw of numpy's global generator)."""

    def __len__(self):
        return 4

    def __getitem__(self, index):
        return torch.tensor([float(os.getpid()), np.random.rand()], dtype=torch.float64)


def test_training_workers_persist_and_draw_each_epochs_augmentations(tmp_path):
    DATASETS.register_module(module=WorkerDraws, force=True)
    runner = Runner(toy_cfg(tmp_path), progress=False)
    draws = {}
    for workers in (0, 1):
        loader = runner.build_dataloader(dict(batch_size=2, num_workers=workers, dataset=dict(type="WorkerDraws"),
                                              sampler=dict(type="DefaultSampler", shuffle=True)), train=True)
        epochs = []
        for epoch in (0, 1, 2):
            loader.dataset.set_epoch(epoch)  # as TrainLoop.run_epoch does: the worker's copy never sees it
            loader.sampler.set_epoch(epoch)
            epochs.append(torch.cat(list(loader)))
        draws[workers] = torch.stack(epochs)                                    # (epoch, sample, 2)
        pids = draws[workers][..., 0]
        if workers:  # one worker process served all three epochs
            assert len(set(pids.flatten().tolist())) == 1 and pids[0, 0] != os.getpid()
    # The same draws as in the main process, and new ones each epoch.
    assert torch.equal(draws[0][..., 1], draws[1][..., 1])
    assert not torch.equal(draws[1][0, :, 1], draws[1][1, :, 1])


def test_a_run_with_a_persistent_worker_resumes_to_the_main_process_runs_weights(tmp_path):
    Runner(toy_cfg(tmp_path / "full"), progress=False).train()
    workers = dict(train_dataloader=dict(batch_size=2, num_workers=1, dataset=dict(type="ToyRegressionDataset"),
                                         sampler=dict(type="DefaultSampler", shuffle=True)))
    cut = toy_cfg(tmp_path / "cut", custom_hooks=[dict(type="InterruptAtIter", at=8)], **workers)
    with pytest.raises(KeyboardInterrupt):
        Runner(cut, progress=False).train()
    resumed = Runner(toy_cfg(tmp_path / "cut", **workers), resume=True, progress=False)
    resumed.train()
    assert resumed.train_loop.dataloader._iterator is None  # its workers were shut down at the end
    full, again = final_weights(tmp_path / "full"), final_weights(tmp_path / "cut")
    for k in full:
        assert torch.equal(full[k], again[k]), k
