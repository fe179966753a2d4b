"""``CheckpointHook``: when the runner writes checkpoints during training, and how many it keeps."""
from __future__ import annotations

from dort_plugin.registry import HOOKS
from registry import ConfigError

from .cfg_values import config_int
from .checkpoint import prune_checkpoints
from .hooks import Hook

_WHERE = "default_hooks.checkpoint"


@HOOKS.register_module()
class CheckpointHook(Hook):
    """Writes ``epoch_N.pth`` every ``interval`` epochs (and after the last) and ``iter_N.pth`` every
    ``interval_iters`` iterations within an epoch; keeps the ``max_keep_ckpts`` newest numbered files.

    Configured by ``default_hooks.checkpoint``. Retention applies to every checkpoint the runner
    writes, the one written when training stops (a budget, a signal, Ctrl-C) included.

    Args:
        interval: epochs between ``epoch_N.pth`` checkpoints (>= 1).
        interval_iters: iterations between mid-epoch ``iter_N.pth`` checkpoints (0: none).
        max_keep_ckpts: how many ``epoch_N`` / ``iter_N`` files to keep, the newest (-1: all);
            ``latest.pth`` always stays.
    """

    priority = 90  # after every other hook: a checkpoint holds what they did in this iteration or epoch

    def __init__(self, interval: int = 1, interval_iters: int = 0, max_keep_ckpts: int = -1):
        args = dict(interval=interval, interval_iters=interval_iters, max_keep_ckpts=max_keep_ckpts)
        self.interval = config_int(args, "interval", _WHERE, minimum=1)
        self.interval_iters = config_int(args, "interval_iters", _WHERE, minimum=0)
        self.max_keep_ckpts = config_int(args, "max_keep_ckpts", _WHERE, minimum=-1)
        if self.max_keep_ckpts == 0:
            raise ConfigError(f"config key {_WHERE}.max_keep_ckpts must be -1 (keep all) or at least 1, got 0")

    def after_train_iter(self, runner, batch_idx, data_batch=None, outputs=None):
        # The last iteration of an epoch is saved as epoch_N instead.
        if (self.interval_iters and runner.iter % self.interval_iters == 0
                and runner.iter_in_epoch < runner.train_loop.iters_per_epoch):
            runner.save_checkpoint(f"iter_{runner.iter}.pth")

    def after_train_epoch(self, runner):
        if runner.epoch % self.interval == 0 or runner.epoch == runner.train_loop.max_epochs:
            runner.save_checkpoint(f"epoch_{runner.epoch}.pth")

    def after_save_checkpoint(self, runner, path):
        prune_checkpoints(runner.work_dir, self.max_keep_ckpts)
