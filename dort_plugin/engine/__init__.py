"""Training engine: runner, training loop, hooks, checkpoints, optimisers.

Importing the package registers the engine's hooks (``Hook``, ``CheckpointHook``, ``LoggerHook``,
``EMAHook``, ``EtaHook``) in ``HOOKS``; the registries import it on their first look-up
(``dort_plugin.registry.LOCATIONS``).
"""
from . import checkpoint_hook, ema, eta, hooks, logger_hook  # noqa: F401  (register the hooks)
