"""Engine hooks, with mmengine's method names, registered in ``HOOKS``."""
from dort_plugin.registry import HOOKS


class Hook:
    """Base hook: every method is a no-op; a hook overrides the points it needs."""

    priority = 50  # lower runs first

    def before_run(self, runner):
        pass

    def after_run(self, runner):
        pass

    def before_train_epoch(self, runner):
        pass

    def after_train_iter(self, runner, batch_idx, data_batch=None, outputs=None):
        pass

    def after_train_epoch(self, runner):
        pass

    def before_save_checkpoint(self, runner, checkpoint: dict):
        """May edit the checkpoint dict about to be written (e.g. add its own state)."""

    def after_save_checkpoint(self, runner, path):
        """Called on the main process after the runner wrote ``path`` (and ``latest.pth``)."""

    def after_load_checkpoint(self, runner, checkpoint: dict):
        """Called on resume, after the runner restored the model, optimiser and counters."""

    def before_test(self, runner):
        pass

    def after_test_iter(self, runner, batch_idx, data_batch=None, outputs=None):
        pass

    def after_test_epoch(self, runner, metrics=None):
        pass


HOOKS.register_module(module=Hook)
