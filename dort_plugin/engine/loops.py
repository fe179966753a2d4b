"""The training loop: epochs of iterations with budgets, as mmengine's ``runner/loops.py``.

:class:`TrainLoop` owns what changes from one iteration to the next (the learning rate, the forward
and backward pass with optional AMP and gradient clipping, the stop on a budget or a signal) and
calls the runner's hooks at mmengine's points. Checkpoints (``CheckpointHook``) and log lines
(``LoggerHook``) are hooks; the runner holds the model, optimiser, counters and checkpoint I/O.
"""
from __future__ import annotations

import contextlib
import math
import time

import torch
from tqdm import tqdm

from .cfg_values import config_float, config_int

# The ``train_cfg`` keys the loop takes (others, e.g. mmengine's ``by_epoch``, are ignored).
TRAIN_CFG_KEYS = ("max_epochs", "max_iters", "max_minutes", "val_interval")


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


class TrainLoop:
    """Epoch-based training, stopped early by an iteration or wall-clock budget or a signal.

    Args:
        runner: the :class:`~dort_plugin.engine.runner.Runner` (model, optimiser, ``schedule``,
            ``scaler``, counters, hooks).
        dataloader: a ``DataLoader``, or its config (built by ``runner.build_dataloader``).
        max_epochs: epochs to train.
        max_iters: stop after this many iterations in all (``None``: no limit).
        max_minutes: stop after this many minutes of training (``None``: no limit).
        val_interval: validate every this many epochs (``0``/``None``: never).
        clip_grad: ``clip_grad_norm_`` arguments (``max_norm``, ``norm_type``), or ``None``.
        amp_dtype: the autocast dtype of the forward pass (:func:`~dort_plugin.engine.amp.amp_dtype`),
            or ``None`` for float32; a float16 run's ``GradScaler`` is the runner's ``scaler``.

    After each iteration ``lr``, ``loss`` (the summed loss tensor) and ``grad_norm`` (``None``
    without clipping) describe it, for the hooks (``LoggerHook``).
    """

    def __init__(self, runner, dataloader, max_epochs=1, max_iters=None, max_minutes=None, val_interval=0,
                 clip_grad=None, amp_dtype: torch.dtype | None = None):
        args = dict(max_epochs=max_epochs, max_iters=max_iters, max_minutes=max_minutes, val_interval=val_interval)
        self.max_epochs = config_int(args, "max_epochs", "train_cfg", minimum=1)
        self.max_iters = config_int(args, "max_iters", "train_cfg", minimum=1, allow_none=True)
        self.max_minutes = config_float(args, "max_minutes", "train_cfg", minimum=0, exclusive_minimum=True,
                                        allow_none=True)
        self.val_interval = config_int(args, "val_interval", "train_cfg", minimum=0, allow_none=True)
        self.runner = runner
        self.dataloader = runner.build_dataloader(dataloader, train=True) if hasattr(dataloader, "keys") \
            else dataloader
        self.clip_grad, self.amp_dtype = clip_grad, amp_dtype
        self.lr, self.loss, self.grad_norm = None, None, None
        self._start, self._bar = None, None

    @property
    def iters_per_epoch(self) -> int:
        return len(self.dataloader)

    def run(self) -> None:
        """Train until ``max_epochs``, validating every ``val_interval`` epochs, or until a stop."""
        runner = self.runner
        self._start = time.time()
        model = runner.wrapped_model()
        try:
            while runner.epoch < self.max_epochs:
                if self.run_epoch(model):
                    return
                if self.val_interval and runner.epoch % self.val_interval == 0 and runner.cfg.get("val_dataloader"):
                    metrics = runner.test(runner.cfg["val_dataloader"], runner.cfg.get("val_evaluator"))
                    runner.log({"event": "val", "epoch": runner.epoch, "metrics": _scalars(metrics)})
                    model.train()
        finally:
            # The loader's persistent workers (and what they cache) end with the training, not
            # whenever the loader object is collected: torch shuts them down with their iterator.
            if getattr(self.dataloader, "_iterator", None) is not None:
                self.dataloader._iterator = None

    def run_epoch(self, model) -> bool:
        """One epoch (or its remainder after a resume). Returns True when training must stop."""
        runner, loader = self.runner, self.dataloader
        loader.dataset.set_epoch(runner.epoch)
        loader.sampler.set_epoch(runner.epoch)
        if hasattr(runner.model, "set_epoch"):  # epoch-dependent augmentation inside the model
            runner.model.set_epoch(runner.epoch)
        # An exact resume: the sampler's order depends only on (seed, epoch), so skipping the samples
        # already consumed continues the epoch where the checkpoint left it.
        loader.sampler.skip = runner.iter_in_epoch * loader.batch_size
        runner.call_hooks("before_train_epoch")
        self._bar = tqdm(total=self.iters_per_epoch, initial=runner.iter_in_epoch, disable=not runner.progress,
                         desc=f"epoch {runner.epoch + 1}", dynamic_ncols=True, leave=False)
        for batch in loader:
            self.run_iter(model, batch)
            if runner.stop_signal is not None or self._over_budget():
                self._bar.close()
                runner.stop_checkpoint = runner.save_checkpoint(f"iter_{runner.iter}.pth")
                reason = "signal" if runner.stop_signal is not None else "budget"
                runner.log({"event": "stopped", "reason": reason, "epoch": runner.epoch, "iter": runner.iter})
                return True
        self._bar.close()
        runner.epoch += 1
        runner.iter_in_epoch = 0
        runner.call_hooks("after_train_epoch")
        return False

    def run_iter(self, model, batch) -> dict:
        """One optimisation step on ``batch``, then the ``after_train_iter`` hooks; returns the loss dict.

        Raises:
            FloatingPointError: the summed loss is not finite (names the epoch, iteration and samples).
        """
        runner = self.runner
        self.lr = runner.schedule.step(runner.epoch, runner.iter)
        batch = move_to_device(batch, runner.device)
        autocast = (torch.autocast(runner.device.type, dtype=self.amp_dtype) if self.amp_dtype is not None
                    else contextlib.nullcontext())
        with autocast:
            losses = model(batch, mode="loss")
        loss = sum(v for k, v in losses.items() if "loss" in k)
        if not torch.isfinite(loss):
            parts = {k: float(v) for k, v in losses.items() if "loss" in k}
            raise FloatingPointError(f"non-finite loss at epoch {runner.epoch + 1} iter {runner.iter} on "
                                     f"samples {_sample_tokens(batch)}: {parts}")
        optimizer, scaler = runner.optimizer, runner.scaler
        optimizer.zero_grad(set_to_none=True)
        if scaler is not None:
            scaler.scale(loss).backward()
            scaler.unscale_(optimizer)
        else:
            loss.backward()
        self.grad_norm = None
        if self.clip_grad:
            self.grad_norm = float(torch.nn.utils.clip_grad_norm_(runner.model.parameters(), **self.clip_grad))
        if scaler is not None:
            scaler.step(optimizer)
            scaler.update()
        else:
            optimizer.step()
        self.loss = loss
        runner.iter += 1
        runner.iter_in_epoch += 1
        if self._bar is not None:
            self._bar.update(1)
            self._bar.set_postfix(loss=f"{loss.item():.3f}", lr=f"{self.lr:.2e}")
        runner.call_hooks("after_train_iter", batch_idx=runner.iter_in_epoch - 1, data_batch=batch, outputs=losses)
        return losses

    def _over_budget(self) -> bool:
        return bool((self.max_iters and self.runner.iter >= self.max_iters) or
                    (self.max_minutes and (time.time() - self._start) / 60 >= self.max_minutes))


def _scalars(metrics) -> dict:
    return {k: v for k, v in (metrics or {}).items()
            if isinstance(v, (int, float)) and not (isinstance(v, float) and math.isnan(v))}
