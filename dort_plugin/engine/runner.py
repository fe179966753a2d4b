"""The runner: builds what a config describes, holds the training state, runs training and inference.

Training is :class:`~dort_plugin.engine.loops.TrainLoop` (``runner.train_loop``); checkpoints and
log lines are written by ``CheckpointHook`` and ``LoggerHook``, which ``default_hooks`` configures
and ``train()`` registers beside the ``custom_hooks`` (:meth:`Runner.register_hook` adds one more).

Config keys read here::

    model, work_dir, seed
    train_dataloader / val_dataloader / test_dataloader =
        dict(batch_size, num_workers, sampler=dict(type=..., shuffle=...), dataset=dict(type=...))
    optim_wrapper = dict(optimizer=dict(type='AdamW', lr=..., weight_decay=...),
                         clip_grad=dict(max_norm=35, norm_type=2), amp=False, amp_dtype=None)
    param_scheduler = [dict(type='MultiStepLR', milestones=[18, 22], gamma=0.1), ...]
    train_cfg = dict(max_epochs=24, val_interval=1, max_iters=None, max_minutes=None)
    default_hooks = dict(checkpoint=dict(interval=1, interval_iters=0, max_keep_ckpts=-1),
                         logger=dict(interval=10))
    custom_hooks = [dict(type=...)]
    val_evaluator / test_evaluator = dict(type='NuScenesMetric', ...)
    load_from = None

Checkpoints (``epoch_N.pth``, ``iter_N.pth``, ``latest.pth``) are written atomically and hold the
model, optimiser, AMP scaler, counters and RNG states; with the per-sample data seeding of
:mod:`dort_plugin.engine.seeding` a resumed run reproduces the uninterrupted one exactly.
``max_keep_ckpts`` (``-1``: all) bounds how many ``epoch_N`` / ``iter_N`` files are kept. A
``KeyboardInterrupt`` or ``SIGTERM`` during training writes a checkpoint of the last finished
iteration before the run stops, so no work is lost; ``train()`` then raises (``KeyboardInterrupt``
or :class:`TrainingInterrupted`) so that no caller mistakes the stop for the end of training.
Number-typed entries are checked as they are read (:mod:`dort_plugin.engine.cfg_values`).
"""
from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from dort_plugin.registry import DATASETS, HOOKS, METRICS, MODELS
from dort_plugin.utils import dist
from registry import ConfigError

from . import ema  # noqa: F401  (registers EMAHook)
from .amp import amp_dtype
from .batch_transfer import WorkerCollate
from .cfg_values import config_int, config_section
from .checkpoint import (
    atomic_torch_save,
    check_resume_state,
    find_resume_checkpoint,
    get_rng_states,
    load_checkpoint,
    remove_stale_checkpoint_temporaries,
    set_rng_states,
)
from .checkpoint_hook import CheckpointHook
from .logger_hook import LoggerHook
from .loops import TRAIN_CFG_KEYS, TrainLoop, move_to_device
from .optim import LRSchedule, build_optimizer
from .samplers import SkipSampler, build_sampler
from .seeding import SeededDataset, set_random_seed

__all__ = ["Runner", "TrainingInterrupted", "move_to_device"]


class TrainingInterrupted(Exception):
    """Training stopped by a signal (``SIGTERM``) after saving a checkpoint to resume from.

    Attributes:
        signum: the signal's number.
        checkpoint: the checkpoint written at the stop (``None`` on processes other than the main one).
    """

    def __init__(self, signum: int, checkpoint):
        self.signum, self.checkpoint = signum, checkpoint
        super().__init__(f"training interrupted by {signal.Signals(signum).name}; checkpoint {checkpoint}")


def lowest_priority(worker_id: int) -> None:
    """A loader worker's ``worker_init_fn`` on CPU runs: the lowest scheduling priority.

    The training step's threads meet at a barrier after every parallel operation, so a worker that
    preempts one of them stalls all of them; at the lowest priority the worker runs in the step's
    idle time instead (the BEVDepth detector's iteration on 2 cores: about 0.85 -> 0.70 s on the
    same batches; docs/results.md, "Training throughput"). The data do not change.
    """
    if hasattr(os, "nice"):  # POSIX
        os.nice(19)


class Runner:
    """Builds everything a config describes and runs ``train()`` or ``test()``.

    Args:
        cfg: a :class:`registry.Config` (or dict) as described in the module docstring.
        work_dir: where logs and checkpoints go (overrides ``cfg.work_dir``).
        seed: global seed (overrides ``cfg.seed``; default 0).
        resume: ``None``, ``True`` (resume from ``work_dir/latest.pth``) or a checkpoint path.
        device: torch device; default: this process's GPU if any, else the CPU.
        progress: show progress bars (main process only).
    """

    def __init__(self, cfg, work_dir=None, seed=None, resume=None, device=None, progress=True):
        self.cfg = cfg
        self.work_dir = Path(work_dir or cfg.get("work_dir") or "work_dirs/default")
        self.seed = int(seed if seed is not None else cfg.get("seed", 0) or 0)
        self.resume_from = resume
        self.distributed = dist.init_distributed(cfg.get("env_cfg", {}).get("backend"))
        self.rank, self.world_size = dist.get_rank(), dist.get_world_size()
        self.device = torch.device(device) if device is not None else dist.default_device()
        self.progress = progress and dist.is_main_process()
        set_random_seed(self.seed + self.rank)

        self.model = MODELS.build(cfg["model"]).to(self.device)
        if cfg.get("load_from"):
            self.load_weights(cfg["load_from"])
        self.hooks = []
        for hook_cfg in cfg.get("custom_hooks", []):
            self.register_hook(HOOKS.build(hook_cfg))
        self.epoch = 0
        self.iter = 0
        self.iter_in_epoch = 0
        self.stop_signal = None  # the signal that asked training to stop
        self.stop_checkpoint = None  # the checkpoint written when training stopped early
        self.train_loop = None

    # ------------------------------------------------------------------ building
    def build_dataloader(self, dl_cfg: dict, train: bool) -> DataLoader:
        where = "train_dataloader" if train else "test/val dataloader"
        if not hasattr(dl_cfg, "keys"):
            raise ConfigError(f"config key {where} must be a dict, got {dl_cfg!r}")
        dl_cfg = dict(dl_cfg)
        batch_size = config_int(dl_cfg, "batch_size", where, default=1, minimum=1)
        num_workers = config_int(dl_cfg, "num_workers", where, default=0, minimum=0)
        dataset = DATASETS.build(dl_cfg["dataset"])
        if train:
            dataset = SeededDataset(dataset, self.seed)
        sampler_cfg = dict(dl_cfg.get("sampler") or dict(type="DefaultSampler", shuffle=train))
        sampler = build_sampler(sampler_cfg, dataset, seed=self.seed, rank=self.rank,
                                world_size=self.world_size)
        # The dataset knows its batch layout; without a collate_fn torch's default collation applies.
        collate_fn = getattr(dataset, "collate_fn", None)
        if num_workers:  # a worker's small tensors cross inside the pickle, not in shared memory
            collate_fn = WorkerCollate(collate_fn)
        # The loader's own generator: creating an iterator must not draw from the global torch RNG,
        # or a resumed run's model randomness (dropout) would shift by one draw.
        generator = torch.Generator().manual_seed(self.seed)
        # On the CPU the workers share the cores with the step's threads (see lowest_priority).
        worker_init = lowest_priority if num_workers and self.device.type == "cpu" else None
        # Training keeps its workers from one epoch to the next (no restart, and what a worker
        # caches, e.g. LoadMultiViewImages(cache_mb=...), lasts); each index carries its epoch.
        return DataLoader(dataset, batch_size=batch_size, sampler=SkipSampler(sampler, tag_epoch=train),
                          num_workers=num_workers, collate_fn=collate_fn, worker_init_fn=worker_init,
                          generator=generator, pin_memory=self.device.type == "cuda",
                          persistent_workers=train and num_workers > 0)

    def wrapped_model(self):
        """The model as training calls it: wrapped in ``DistributedDataParallel`` under DDP."""
        if not self.distributed:
            return self.model
        if not hasattr(self, "_ddp"):
            from torch.nn.parallel import DistributedDataParallel
            ids = [self.device.index] if self.device.type == "cuda" else None
            self._ddp = DistributedDataParallel(
                self.model, device_ids=ids,
                find_unused_parameters=self.cfg.get("find_unused_parameters", False))
        return self._ddp

    # ------------------------------------------------------------------ checkpoints
    def load_weights(self, path, strict: bool = False) -> None:
        """Load model weights from a checkpoint (its ``state_dict``, or the whole file).

        Args:
            path: the checkpoint.
            strict: every key must match (names and shapes); else the matching keys are loaded,
                a warning gives the counts, and a file with no matching key is an error.
        """
        state = load_checkpoint(path)
        state = state.get("state_dict", state) if isinstance(state, dict) else state
        if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
            raise ValueError(f"load_from {path}: not a checkpoint of model weights "
                             "(expected a dict of tensors, or one under 'state_dict')")
        if strict:
            self.model.load_state_dict(state, strict=True)
            return
        own = self.model.state_dict()
        matching = {k: v for k, v in state.items() if k in own and own[k].shape == v.shape}
        reshaped = [k for k in state if k in own and own[k].shape != state[k].shape]
        if not matching:
            raise ValueError(
                f"load_from {path}: none of its {len(state)} keys matches the {len(own)} keys of the "
                f"model {type(self.model).__name__} (a checkpoint of another model?)")
        missing, unexpected = self.model.load_state_dict(matching, strict=False)
        unexpected = [k for k in state if k not in own]
        if dist.is_main_process() and (missing or unexpected or reshaped):
            print(f"warning: load_from {path}: loaded {len(matching)} of the model's {len(own)} keys; "
                  f"{len(missing) - len(reshaped)} missing, {len(unexpected)} unexpected, "
                  f"{len(reshaped)} of another shape (e.g. {(reshaped or missing or unexpected)[0]})")

    def _checkpoint_state(self) -> dict:
        return {
            "meta": {"epoch": self.epoch, "iter": self.iter, "iter_in_epoch": self.iter_in_epoch,
                     "seed": self.seed, "world_size": self.world_size},
            "state_dict": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scaler": self.scaler.state_dict() if self.scaler is not None else {},
            "rng": get_rng_states(),
        }

    def save_checkpoint(self, name: str) -> Path | None:
        """Write ``work_dir/name`` and ``latest.pth`` (main process only; others return ``None``)."""
        if not dist.is_main_process():
            return None
        state = self._checkpoint_state()
        self.call_hooks("before_save_checkpoint", checkpoint=state)
        path = atomic_torch_save(state, self.work_dir / name)
        atomic_torch_save(state, self.work_dir / "latest.pth")
        self.call_hooks("after_save_checkpoint", path=path)  # CheckpointHook prunes old files
        return path

    def _resume(self, path) -> None:
        """Restore the training state from ``path``, or (``True``) from the work dir's newest one."""
        if path is True:
            path, state, skipped = find_resume_checkpoint(self.work_dir, map_location=self.device)
            if skipped and dist.is_main_process():
                print(f"warning: resume: skipped newer unusable checkpoints ({'; '.join(skipped)}); "
                      f"resuming from {path}")
        else:
            state = load_checkpoint(path, map_location=self.device)
            check_resume_state(state, path)
        self.model.load_state_dict(state["state_dict"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.scaler is not None and state.get("scaler"):
            self.scaler.load_state_dict(state["scaler"])
        meta = state["meta"]
        if meta.get("world_size", 1) != self.world_size:
            raise RuntimeError(f"resume {path}: saved with {meta['world_size']} processes, now "
                               f"{self.world_size}; exact resume needs the same number")
        self.epoch, self.iter, self.iter_in_epoch = meta["epoch"], meta["iter"], meta["iter_in_epoch"]
        set_rng_states(state["rng"])
        self.call_hooks("after_load_checkpoint", checkpoint=state)
        self.log({"event": "resume", "checkpoint": str(path), **meta})

    # ------------------------------------------------------------------ logging
    def log(self, record: dict) -> None:
        """Append ``record`` to ``work_dir/log.jsonl`` (main process only)."""
        if not dist.is_main_process():
            return
        self.work_dir.mkdir(parents=True, exist_ok=True)
        with open(self.work_dir / "log.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")

    # ------------------------------------------------------------------ hooks
    def register_hook(self, hook) -> None:
        """Add ``hook``; hooks run in ascending ``priority`` (default 50), equal ones in the order added."""
        self.hooks.append(hook)
        self.hooks.sort(key=lambda h: getattr(h, "priority", 50))  # stable: keeps the order of equals

    def call_hooks(self, name: str, **kwargs) -> None:
        for hook in self.hooks:
            getattr(hook, name)(self, **kwargs)

    # ------------------------------------------------------------------ training
    def _request_stop(self, signum, frame):
        self.stop_signal = signum

    def _register_default_hooks(self) -> None:
        """``CheckpointHook`` and ``LoggerHook`` from ``default_hooks.checkpoint`` / ``.logger``
        (a section without ``type`` configures the default hook)."""
        hooks_cfg = config_section(self.cfg, "default_hooks")
        for key, hook_type in (("checkpoint", CheckpointHook), ("logger", LoggerHook)):
            section = config_section(hooks_cfg, key, "default_hooks")
            section.setdefault("type", hook_type)
            self.register_hook(HOOKS.build(section))

    def train(self) -> torch.nn.Module:
        """Train as ``train_cfg`` says (:class:`~dort_plugin.engine.loops.TrainLoop`); returns the model.

        Raises:
            KeyboardInterrupt: after writing ``iter_N.pth`` of the last finished iteration.
            TrainingInterrupted: ``SIGTERM`` arrived; the checkpoint of the stop was written.
        """
        cfg = self.cfg
        train_cfg = config_section(cfg, "train_cfg")
        self._register_default_hooks()
        optim_cfg = dict(cfg.get("optim_wrapper", {}))
        autocast_dtype = amp_dtype(optim_cfg, self.device)
        self.train_loop = TrainLoop(self, cfg["train_dataloader"], clip_grad=optim_cfg.get("clip_grad"),
                                    amp_dtype=autocast_dtype,
                                    **{k: train_cfg[k] for k in TRAIN_CFG_KEYS if k in train_cfg})
        self.optimizer = build_optimizer(self.model, optim_cfg.get("optimizer", dict(type="AdamW", lr=2e-4)))
        self.schedule = LRSchedule(self.optimizer, cfg.get("param_scheduler"), self.train_loop.iters_per_epoch)
        # bfloat16 has float32's exponent range: only float16 needs its loss scaled.
        self.scaler = torch.amp.GradScaler(self.device.type) if autocast_dtype == torch.float16 else None
        if dist.is_main_process():
            remove_stale_checkpoint_temporaries(self.work_dir)  # left by a kill during a write
        if self.resume_from:
            self._resume(self.resume_from)
        if dist.is_main_process():
            self.work_dir.mkdir(parents=True, exist_ok=True)
            if hasattr(cfg, "dump"):
                cfg.dump(self.work_dir / "config.py")

        self.wrapped_model().train()
        previous = signal.signal(signal.SIGTERM, self._request_stop) if _in_main_thread() else None
        self.call_hooks("before_run")
        try:
            self.train_loop.run()
        except KeyboardInterrupt:
            self.save_checkpoint(f"iter_{self.iter}.pth")
            self.log({"event": "interrupted", "epoch": self.epoch, "iter": self.iter})
            raise
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
        if self.stop_signal is not None:
            raise TrainingInterrupted(self.stop_signal, self.stop_checkpoint)
        self.call_hooks("after_run")
        return self.model

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def predict(self, dl_cfg) -> tuple[list, object]:
        """Predictions (on the CPU, with ``sample_token``) for every sample of a dataloader config."""
        loader = self.build_dataloader(dl_cfg, train=False)
        self.model.eval()
        self.call_hooks("before_test")
        results = []
        for i, batch in enumerate(tqdm(loader, disable=not self.progress, desc="inference",
                                       dynamic_ncols=True, leave=False)):
            batch = move_to_device(batch, self.device)
            outputs = move_to_device(self.model.predict(batch), "cpu")
            for out, meta in zip(outputs, batch.get("metas", [{}] * len(outputs))):
                out.setdefault("sample_token", meta.get("sample_token"))
            self.call_hooks("after_test_iter", batch_idx=i, data_batch=batch, outputs=outputs)
            results.extend(outputs)
        gathered = dist.all_gather_objects(results)
        results = [r for part in gathered for r in part]
        # Samplers may pad to equal shards; keep one prediction per sample.
        unique = {}
        for r in results:
            unique.setdefault(r["sample_token"], r)
        return list(unique.values()), loader.dataset

    def test(self, dl_cfg=None, evaluator_cfg=None) -> dict:
        """Inference plus evaluation; returns the metric dict (empty without an evaluator)."""
        dl_cfg = dl_cfg or self.cfg["test_dataloader"]
        evaluator_cfg = evaluator_cfg if evaluator_cfg is not None else self.cfg.get("test_evaluator")
        results, dataset = self.predict(dl_cfg)
        # Kept for callers that also want the predictions or the evaluator's full summaries.
        self.last_results, self.last_dataset, self.last_evaluator = results, dataset, None
        metrics = {}
        if evaluator_cfg and dist.is_main_process():
            self.last_evaluator = METRICS.build(evaluator_cfg)
            metrics = self.last_evaluator.evaluate(results, dataset)
        self.call_hooks("after_test_epoch", metrics=metrics)
        return metrics


def _in_main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()
