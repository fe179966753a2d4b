"""``EtaHook``: says, early in a run with an iteration schedule, when it will end.

A fixed number of iterations gives the same result on any machine, but not in the same time: on a
slow or busy machine a run takes longer. After ``after_iters`` iterations this hook prints the
measured time per iteration and the expected end, once, so a user knows what to expect (mmengine's
``IterTimerHook`` logs an ETA in the same spirit).
"""
from __future__ import annotations

import time

from dort_plugin.registry import HOOKS
from dort_plugin.utils import dist

from .hooks import Hook


@HOOKS.register_module()
class EtaHook(Hook):
    """Args:
        name: what the run is, for the message (e.g. ``'detector'``).
        after_iters: how many iterations to time before estimating (the first ones, which include
            the loader's start-up, are not representative below ~5).
    """

    def __init__(self, name: str = "training", after_iters: int = 10):
        if int(after_iters) < 1:
            raise ValueError(f"EtaHook: after_iters must be >= 1, got {after_iters}")
        self.name, self.after_iters = str(name), int(after_iters)
        self.message = None  # the estimate printed, kept for callers and tests

    def before_run(self, runner):
        self._start_iter, self._start = runner.iter, time.time()

    def after_train_iter(self, runner, batch_idx, data_batch=None, outputs=None):
        done = runner.iter - self._start_iter
        max_iters = (runner.cfg.get("train_cfg") or {}).get("max_iters")
        if self.message is not None or not max_iters:
            return
        # A run shorter than after_iters still gets its estimate, one iteration before its end.
        if done != min(self.after_iters, max(int(max_iters) - self._start_iter - 1, 1)):
            return
        per_iter = (time.time() - self._start) / done
        left = max(int(max_iters) - runner.iter, 0) * per_iter
        finish = time.strftime("%H:%M", time.localtime(time.time() + left))
        self.message = (f"[{self.name}] {per_iter:.2f} s per iteration: {max(int(max_iters) - runner.iter, 0)} "
                        f"iterations left, about {left / 60:.1f} min (ends near {finish})")
        if dist.is_main_process():
            print(self.message, flush=True)
