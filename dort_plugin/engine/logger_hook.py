"""``LoggerHook``: the training log lines of ``log.jsonl`` (losses, learning rate, timing)."""
from __future__ import annotations

import time

from dort_plugin.registry import HOOKS
from dort_plugin.utils import dist

from .cfg_values import config_int
from .hooks import Hook


@HOOKS.register_module()
class LoggerHook(Hook):
    """Every ``interval`` iterations and at the end of each epoch, appends a ``train`` record to
    ``log.jsonl``: ``epoch``, ``iter``, ``lr``, ``loss``, each loss term, ``time_per_iter`` and
    ``grad_norm`` (with gradient clipping).

    Losses are means over all processes, so every process must run this hook (it does: hooks run
    on every rank; only the main process writes). Configured by ``default_hooks.logger``.

    Args:
        interval: iterations between records (>= 1).
    """

    priority = 60  # after the custom hooks (50), before CheckpointHook (90), as mmengine orders them

    def __init__(self, interval: int = 10):
        self.interval = config_int(dict(interval=interval), "interval", "default_hooks.logger", minimum=1)
        self._last = None

    def before_train_epoch(self, runner):
        self._last = time.time()

    def after_train_iter(self, runner, batch_idx, data_batch=None, outputs=None):
        loop = runner.train_loop
        if runner.iter % self.interval and runner.iter_in_epoch != loop.iters_per_epoch:
            return
        now = time.time()
        parts = {k: float(dist.all_reduce_mean(v.detach().float())) for k, v in outputs.items()}
        record = {"event": "train", "epoch": runner.epoch + 1, "iter": runner.iter, "lr": loop.lr,
                  "loss": float(dist.all_reduce_mean(loop.loss.detach())),
                  "time_per_iter": (now - self._last) / self.interval, **parts}
        if loop.grad_norm is not None:
            record["grad_norm"] = loop.grad_norm
        runner.log(record)
        self._last = now
