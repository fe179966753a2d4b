"""Imported names of new-format configs, kept as dotted paths until something is built.

A new-format config says ``from dort_plugin.models import DORT`` and ``type=DORT``. Loading it must
not import anything (the config may name torch classes, or packages of another machine), so the
name is bound to a :class:`LazyProxy` while the file runs: attribute access extends its path
(``nn.ReLU`` is ``'torch.nn.ReLU'``), calling it or computing with it is an error. In the loaded
config every proxy becomes a :class:`LazyImport`, a ``str`` holding the dotted path (what mmengine's
``to_dict`` and dumps hold too), which registries resolve with :func:`import_object`.
"""
import importlib
import inspect
from typing import Any, Optional

from .errors import ConfigError, ConfigImportError


class LazyImport(str):
    """The dotted import path of a name imported by a new-format config (a ``str``).

    Attributes:
        location: ``'file, line N'`` of the import statement.
    """

    def __new__(cls, dotted: str, location: str = ""):
        obj = super().__new__(cls, dotted)
        obj.location = location
        return obj

    def __reduce__(self):
        return (LazyImport, (str(self), self.location))

    def build(self) -> Any:
        """Imports and returns the object.

        Raises:
            ConfigImportError: the path does not name an importable object (the message gives
                the import statement's location).
        """
        obj = import_object(str(self))
        if obj is None:
            raise ConfigImportError(f"{self.location or '<config>'}: cannot import {str(self)!r}")
        return obj


class LazyProxy:
    """Stands for an imported name while a new-format config runs (see the module docstring)."""

    def __init__(self, dotted: str, location: str):
        object.__setattr__(self, "_dotted", dotted)
        object.__setattr__(self, "_location", location)

    def __getattr__(self, name: str) -> "LazyProxy":
        if name.startswith("__"):  # copy/pickle/inspect probing, not config code
            raise AttributeError(name)
        return LazyProxy(f"{self._dotted}.{name}", self._location)

    def __setattr__(self, name: str, value: Any) -> None:
        raise ConfigError(f"{self._location}: {self._dotted!r} is imported lazily; its attributes "
                          f"cannot be set in a config")

    def __call__(self, *args, **kwargs):
        name = self._dotted.rsplit(".", 1)[-1]
        raise ConfigError(f"{self._location}: {self._dotted!r} is imported lazily and cannot be "
                          f"called while the config loads; put it in a dict (type={name}) to be "
                          f"built later")

    def __deepcopy__(self, memo) -> "LazyProxy":
        return self

    def __repr__(self) -> str:
        return f"<lazy import {self._dotted}>"

    def to_lazy_import(self) -> LazyImport:
        return LazyImport(self._dotted, self._location)


def resolve_proxies(value: Any) -> Any:
    """``value`` with every :class:`LazyProxy` (in dicts, lists, tuples) made a :class:`LazyImport`."""
    if isinstance(value, LazyProxy):
        return value.to_lazy_import()
    if isinstance(value, dict):
        for key, item in list(value.items()):
            dict.__setitem__(value, key, resolve_proxies(item))
        return value
    if isinstance(value, list):
        value[:] = [resolve_proxies(v) for v in value]
        return value
    if type(value) is tuple:
        return tuple(resolve_proxies(v) for v in value)
    return value


def import_object(dotted: str) -> Optional[Any]:
    """The object a dotted path names (``'collections.OrderedDict'``), or None if there is none.

    The longest importable module prefix is imported and the rest is read as attributes, so a
    module attribute wins over a submodule of the same name. A module that exists but fails to
    import raises its error; a path that reaches a module and stops there gives None (a
    ``type`` must be a class or function).
    """
    parts = dotted.split(".")
    if not all(p.isidentifier() for p in parts):
        return None
    try:
        obj: Any = importlib.import_module(parts[0])
    except ModuleNotFoundError as e:
        if e.name == parts[0]:
            return None
        raise
    prefix = parts[0]
    for part in parts[1:]:
        prefix = f"{prefix}.{part}"
        if hasattr(obj, part):
            obj = getattr(obj, part)
            continue
        if not inspect.ismodule(obj):
            return None
        try:
            obj = importlib.import_module(prefix)
        except ModuleNotFoundError as e:
            if e.name == prefix:
                return None
            raise
    return None if inspect.ismodule(obj) else obj
