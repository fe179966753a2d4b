"""Every project component in mmengine's registries, under the scope ``dort``.

Importing this module (it needs mmengine, a test-extra dependency) creates one child registry of
scope ``dort`` under each of mmengine's root ``MODELS``, ``DATASETS``, ``TRANSFORMS``, ``HOOKS``,
``METRICS`` and ``TASK_UTILS``, and registers into it every component of the matching
:mod:`dort_plugin.registry` registry, under the same names. An mmengine-based project then builds
``dict(type='dort.DORT', ...)`` (or ``type='DORT'`` with ``default_scope='dort'``) after
``custom_imports=dict(imports=['dort_plugin.mmengine'])`` in its config.

Only the outermost object is built by mmengine: its nested cfgs (``backbone=dict(type='ResNet')``)
are built by the component itself, through this project's registries, so nested names are the
project's (or dotted import paths), and a DORT config runs unchanged on either side.
"""
import mmengine.registry as mm_registry
from mmengine.registry import Registry as MMEngineRegistry

from dort_plugin import registry as dort_registry

SCOPE = "dort"
# (name of the registry in dort_plugin.registry and in mmengine.registry)
BRIDGED = ("MODELS", "DATASETS", "TRANSFORMS", "HOOKS", "METRICS", "TASK_UTILS")


def _child(root: MMEngineRegistry) -> MMEngineRegistry:
    """The ``dort`` child of an mmengine root registry (created once; a re-import reuses it)."""
    existing = root._children.get(SCOPE)  # mmengine keeps children by scope
    if existing is not None:
        return existing
    return MMEngineRegistry(root.name, parent=root, scope=SCOPE)


def register_all() -> dict:
    """Registers every project component into the ``dort`` children of mmengine's registries.

    Returns:
        ``{registry name: the mmengine child registry}``, e.g. ``{'MODELS': <Registry model>}``.
    """
    children = {}
    for name in BRIDGED:
        ours = getattr(dort_registry, name)
        child = _child(getattr(mm_registry, name))
        for key, component in ours.module_dict.items():  # imports the project's packages
            child.register_module(name=key, module=component, force=True)
        children[name] = child
    return children


_CHILDREN = register_all()
MODELS = _CHILDREN["MODELS"]
DATASETS = _CHILDREN["DATASETS"]
TRANSFORMS = _CHILDREN["TRANSFORMS"]
HOOKS = _CHILDREN["HOOKS"]
METRICS = _CHILDREN["METRICS"]
TASK_UTILS = _CHILDREN["TASK_UTILS"]

__all__ = ["SCOPE", "register_all", "MODELS", "DATASETS", "TRANSFORMS", "HOOKS", "METRICS",
           "TASK_UTILS"]
