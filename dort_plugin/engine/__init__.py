"""Training engine: runner, hooks, checkpoints, optimisers, distributed helpers.

Importing the package registers the engine's hooks (``Hook``, ``EMAHook``, ``EtaHook``) in ``HOOKS``; the
registries import it on their first look-up (``dort_plugin.registry.LOCATIONS``).
"""
from . import ema, eta, hooks  # noqa: F401  (register the hooks)
