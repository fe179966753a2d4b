"""The training and inference loops (mmengine-like config keys, a small readable core).

Config keys read here::

    model, work_dir, seed
    train_dataloader / val_dataloader / test_dataloader =
        dict(batch_size, num_workers, sampler=dict(type=..., shuffle=...), dataset=dict(type=...))
    optim_wrapper = dict(optimizer=dict(type='AdamW', lr=..., weight_decay=...),
                         clip_grad=dict(max_norm=35, norm_type=2), amp=False)
    param_scheduler = [dict(type='MultiStepLR', milestones=[18, 22], gamma=0.1), ...]
    train_cfg = dict(max_epochs=24, val_interval=1, max_iters=None, max_minutes=None)
    default_hooks = dict(checkpoint=dict(interval=1, interval_iters=0), logger=dict(interval=10))
    custom_hooks = [dict(type=...)]
    val_evaluator / test_evaluator = dict(type='NuScenesMetric', ...)
    load_from = None

Checkpoints (``epoch_N.pth``, ``iter_N.pth``, ``latest.pth``) are written atomically and hold the
model, optimiser, AMP scaler, counters and RNG states; with the per-sample data seeding of
:mod:`dort_plugin.engine.seeding` a resumed run reproduces the uninterrupted one exactly. A
``KeyboardInterrupt`` or ``SIGTERM`` during training writes a checkpoint of the last finished
iteration before the run stops, so no work is lost.
"""
from __future__ import annotations

import contextlib
import json
import math
import signal
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from dort_plugin.registry import DATASETS, HOOKS, METRICS, MODELS
from . import dist
from . import ema  # noqa: F401  (registers EMAHook)
from .checkpoint import atomic_torch_save, get_rng_states, load_checkpoint, set_rng_states
from .optim import LRSchedule, build_optimizer
from .samplers import SkipSampler, build_sampler
from .seeding import SeededDataset, set_random_seed


def move_to_device(data, device):
    """Recursively move tensors of a batch (dicts, lists, tuples) to ``device``."""
    if isinstance(data, torch.Tensor):
        return data.to(device, non_blocking=True)
    if isinstance(data, dict):
        return {k: move_to_device(v, device) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return type(data)(move_to_device(v, device) for v in data)
    return data


def _sample_tokens(batch) -> list:
    return [m.get("sample_token", "?") for m in batch.get("metas", [])] if isinstance(batch, dict) else []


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
        self.hooks = [HOOKS.build(h) for h in cfg.get("custom_hooks", [])]
        self.hooks.sort(key=lambda h: getattr(h, "priority", 50))
        self.epoch = 0
        self.iter = 0
        self.iter_in_epoch = 0
        self._stop_requested = False

    # ------------------------------------------------------------------ building
    def build_dataloader(self, dl_cfg: dict, train: bool) -> DataLoader:
        dl_cfg = dict(dl_cfg)
        dataset = DATASETS.build(dl_cfg["dataset"])
        if train:
            dataset = SeededDataset(dataset, self.seed)
        sampler_cfg = dict(dl_cfg.get("sampler") or dict(type="DefaultSampler", shuffle=train))
        sampler = build_sampler(sampler_cfg, dataset, seed=self.seed, rank=self.rank,
                                world_size=self.world_size)
        collate_fn = getattr(dataset, "collate_fn", None)
        if collate_fn is None:
            from dort_plugin.datasets.collate import collate as collate_fn
        # The loader's own generator: creating an iterator must not draw from the global torch RNG,
        # or a resumed run's model randomness (dropout) would shift by one draw.
        generator = torch.Generator().manual_seed(self.seed)
        return DataLoader(dataset, batch_size=dl_cfg.get("batch_size", 1), sampler=SkipSampler(sampler),
                          num_workers=dl_cfg.get("num_workers", 0), collate_fn=collate_fn,
                          generator=generator, pin_memory=self.device.type == "cuda")

    def _wrapped_model(self):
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
        state = load_checkpoint(path)
        state = state.get("state_dict", state)
        missing, unexpected = self.model.load_state_dict(state, strict=strict)
        if dist.is_main_process() and (missing or unexpected):
            print(f"load_from {path}: {len(missing)} missing keys, {len(unexpected)} unexpected keys")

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
        if not dist.is_main_process():
            return None
        state = self._checkpoint_state()
        self.call_hooks("before_save_checkpoint", checkpoint=state)
        path = atomic_torch_save(state, self.work_dir / name)
        atomic_torch_save(state, self.work_dir / "latest.pth")
        return path

    def _resume(self, path) -> None:
        state = load_checkpoint(path, map_location=self.device)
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
        self._log({"event": "resume", "checkpoint": str(path), **meta})

    # ------------------------------------------------------------------ logging
    def _log(self, record: dict) -> None:
        if not dist.is_main_process():
            return
        self.work_dir.mkdir(parents=True, exist_ok=True)
        with open(self.work_dir / "log.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")

    # ------------------------------------------------------------------ hooks
    def call_hooks(self, name: str, **kwargs) -> None:
        for hook in self.hooks:
            getattr(hook, name)(self, **kwargs)

    # ------------------------------------------------------------------ training
    def _request_stop(self, signum, frame):
        self._stop_requested = True

    def train(self) -> torch.nn.Module:
        cfg = self.cfg
        train_cfg = dict(cfg.get("train_cfg", {}))
        max_epochs = train_cfg.get("max_epochs", 1)
        max_iters = train_cfg.get("max_iters")
        max_minutes = train_cfg.get("max_minutes")
        hooks_cfg = dict(cfg.get("default_hooks", {}))
        ckpt_cfg = dict(hooks_cfg.get("checkpoint", {}))
        log_interval = dict(hooks_cfg.get("logger", {})).get("interval", 10)

        loader = self.build_dataloader(cfg["train_dataloader"], train=True)
        iters_per_epoch = len(loader)
        optim_cfg = dict(cfg.get("optim_wrapper", {}))
        self.optimizer = build_optimizer(self.model, optim_cfg.get("optimizer", dict(type="AdamW", lr=2e-4)))
        self.schedule = LRSchedule(self.optimizer, cfg.get("param_scheduler"), iters_per_epoch)
        clip = optim_cfg.get("clip_grad")
        amp = bool(optim_cfg.get("amp", False)) and self.device.type == "cuda"
        self.scaler = torch.amp.GradScaler("cuda") if amp else None
        if self.resume_from:
            path = self.work_dir / "latest.pth" if self.resume_from is True else self.resume_from
            self._resume(path)
        if dist.is_main_process():
            self.work_dir.mkdir(parents=True, exist_ok=True)
            if hasattr(cfg, "dump"):
                cfg.dump(self.work_dir / "config.py")

        model = self._wrapped_model()
        model.train()
        start = time.time()
        previous = signal.signal(signal.SIGTERM, self._request_stop) if _in_main_thread() else None
        self.call_hooks("before_run")
        try:
            while self.epoch < max_epochs:
                if self._train_epoch(model, loader, iters_per_epoch, clip, amp, log_interval,
                                     ckpt_cfg, max_iters, max_minutes, start):
                    break
                if (self.epoch % ckpt_cfg.get("interval", 1) == 0) or self.epoch == max_epochs:
                    self.save_checkpoint(f"epoch_{self.epoch}.pth")
                val_interval = train_cfg.get("val_interval", 0)
                if val_interval and self.epoch % val_interval == 0 and cfg.get("val_dataloader"):
                    metrics = self.test(cfg["val_dataloader"], cfg.get("val_evaluator"))
                    self._log({"event": "val", "epoch": self.epoch, "metrics": _scalars(metrics)})
                    model.train()
        except KeyboardInterrupt:
            self.save_checkpoint(f"iter_{self.iter}.pth")
            self._log({"event": "interrupted", "epoch": self.epoch, "iter": self.iter})
            raise
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
        self.call_hooks("after_run")
        return self.model

    def _train_epoch(self, model, loader, iters_per_epoch, clip, amp, log_interval, ckpt_cfg,
                     max_iters, max_minutes, start) -> bool:
        """One epoch (or its remainder after a resume). Returns True when training must stop."""
        loader.dataset.set_epoch(self.epoch)
        loader.sampler.set_epoch(self.epoch)
        if hasattr(self.model, "set_epoch"):  # epoch-dependent augmentation inside the model
            self.model.set_epoch(self.epoch)
        loader.sampler.skip = self.iter_in_epoch * loader.batch_size
        self.call_hooks("before_train_epoch")
        bar = tqdm(total=iters_per_epoch, initial=self.iter_in_epoch, disable=not self.progress,
                   desc=f"epoch {self.epoch + 1}", dynamic_ncols=True, leave=False)
        t_last = time.time()
        for batch in loader:
            lr = self.schedule.step(self.epoch, self.iter)
            batch = move_to_device(batch, self.device)
            autocast = torch.autocast("cuda", dtype=torch.float16) if amp else contextlib.nullcontext()
            with autocast:
                losses = model(batch, mode="loss")
            loss = sum(v for k, v in losses.items() if "loss" in k)
            if not torch.isfinite(loss):
                parts = {k: float(v) for k, v in losses.items() if "loss" in k}
                raise FloatingPointError(f"non-finite loss at epoch {self.epoch + 1} iter {self.iter} on "
                                         f"samples {_sample_tokens(batch)}: {parts}")
            self.optimizer.zero_grad(set_to_none=True)
            if self.scaler is not None:
                self.scaler.scale(loss).backward()
                self.scaler.unscale_(self.optimizer)
            else:
                loss.backward()
            grad_norm = None
            if clip:
                grad_norm = float(torch.nn.utils.clip_grad_norm_(self.model.parameters(), **clip))
            if self.scaler is not None:
                self.scaler.step(self.optimizer)
                self.scaler.update()
            else:
                self.optimizer.step()
            self.iter += 1
            self.iter_in_epoch += 1
            bar.update(1)
            bar.set_postfix(loss=f"{loss.item():.3f}", lr=f"{lr:.2e}")
            self.call_hooks("after_train_iter", batch_idx=self.iter_in_epoch - 1, data_batch=batch,
                            outputs=losses)
            if self.iter % log_interval == 0 or self.iter_in_epoch == iters_per_epoch:
                now = time.time()
                # Logged losses are means over all processes (every rank reaches this point).
                parts = {k: float(dist.all_reduce_mean(v.detach().float())) for k, v in losses.items()}
                record = {"event": "train", "epoch": self.epoch + 1, "iter": self.iter, "lr": lr,
                          "loss": float(dist.all_reduce_mean(loss.detach())),
                          "time_per_iter": (now - t_last) / log_interval, **parts}
                if grad_norm is not None:
                    record["grad_norm"] = grad_norm
                self._log(record)
                t_last = now
            interval_iters = ckpt_cfg.get("interval_iters", 0)
            if interval_iters and self.iter % interval_iters == 0 and self.iter_in_epoch < iters_per_epoch:
                self.save_checkpoint(f"iter_{self.iter}.pth")
            over_budget = (max_iters and self.iter >= max_iters) or \
                (max_minutes and (time.time() - start) / 60 >= max_minutes)
            if self._stop_requested or over_budget:
                bar.close()
                self.save_checkpoint(f"iter_{self.iter}.pth")
                reason = "signal" if self._stop_requested else "budget"
                self._log({"event": "stopped", "reason": reason, "epoch": self.epoch, "iter": self.iter})
                return True
        bar.close()
        self.epoch += 1
        self.iter_in_epoch = 0
        self.call_hooks("after_train_epoch")
        return False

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


def _scalars(metrics) -> dict:
    return {k: v for k, v in (metrics or {}).items()
            if isinstance(v, (int, float)) and not (isinstance(v, float) and math.isnan(v))}
