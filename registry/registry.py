"""A string -> class registry in the style of mmengine, with lazy imports and helpful errors."""
import difflib
import importlib
import importlib.util
import sys
from typing import Any, Callable, Dict, Iterable, Iterator, Optional, Tuple

from .errors import DuplicateRegistrationError, RegistryError, UnknownTypeError
from .lazy_import import import_object


def _caller_site(depth: int) -> str:
    """``file:line`` of the frame ``depth`` levels above the caller (used to name registration sites)."""
    frame = sys._getframe(depth + 1)
    return f"{frame.f_code.co_filename}:{frame.f_lineno}"


def _infer_scope(depth: int) -> str:
    """Top-level package of the module that created the registry (mmengine's default scope)."""
    module = sys._getframe(depth + 1).f_globals.get("__name__", "")
    return module.split(".")[0]


def _import_location(location: str) -> None:
    """Imports ``location`` unless that module (or a package above it) does not exist.

    Only a genuinely absent module is skipped; an error raised while importing one that exists
    propagates, so a broken plugin module is never silently ignored.
    """
    try:
        spec = importlib.util.find_spec(location)
    except ModuleNotFoundError as e:  # a parent package is missing
        if e.name and (location == e.name or location.startswith(e.name + ".")):
            return
        raise
    if spec is not None:
        importlib.import_module(location)


class Registry:
    """Maps names to classes (or functions) so that configs can name components by string.

    Args:
        name: what the registry holds, e.g. ``'model'`` (used in messages).
        parent: a parent registry (of this class: to put components into mmengine's registries,
            use ``dort_plugin.mmengine``); look-ups that miss here continue in the parent, and
            ``get('scope.Name')`` reaches any registry of the tree by its scope.
        scope: the scope of this registry; defaults to the top-level package that created it.
        locations: module names imported on the first look-up, so that their components register
            themselves without the user importing them (a missing module is skipped, a broken one
            raises).
    """

    def __init__(self, name: str, parent: Optional["Registry"] = None, scope: Optional[str] = None,
                 locations: Iterable[str] = ()):
        if parent is not None and not isinstance(parent, Registry):
            raise TypeError(f"the parent of the {name!r} registry must be a registry.Registry, got "
                            f"{_qualname(type(parent))}; an mmengine Registry cannot be a parent "
                            f"(import dort_plugin.mmengine to register the components into "
                            f"mmengine's registries instead)")
        self.name = name
        self.parent = parent
        self.scope = scope if scope is not None else _infer_scope(1)
        self.locations: Tuple[str, ...] = tuple(locations)
        self.children: Dict[str, "Registry"] = {}
        self._modules: Dict[str, Any] = {}
        self._sites: Dict[str, str] = {}
        self._imported = False
        if parent is not None:
            if self.scope in parent.children:
                raise RegistryError(f"the {parent.name} registry already has a child of scope {self.scope!r}")
            parent.children[self.scope] = self

    # -- registration -------------------------------------------------------------------------
    def register_module(self, name=None, force: bool = False, module: Any = None):
        """Registers ``module`` under ``name`` (default: its ``__name__``), as a call or decorator.

        Args:
            name: a name, a list of names (aliases) or None for ``module.__name__``.
            force: replace an existing registration instead of raising.
            module: the class or function; when None, a decorator is returned.

        Registering again from the same line (a module imported a second time) replaces the
        old entry.

        Raises:
            DuplicateRegistrationError: the name is taken (the message names both sites).
        """
        if not (name is None or isinstance(name, str) or
                (isinstance(name, (list, tuple)) and all(isinstance(n, str) for n in name))):
            raise TypeError(f"name must be None, a str or a list of str, got {name!r}")
        site = _caller_site(1)

        def _register(obj):
            if not callable(obj):
                raise TypeError(f"only classes and functions can be registered, got {obj!r}")
            names = [name] if isinstance(name, str) else list(name or [obj.__name__])
            for n in names:
                old = self._modules.get(n)
                reloaded = self._sites.get(n) == site and _qualname(old) == _qualname(obj)
                if old is not None and old is not obj and not (force or reloaded):
                    raise DuplicateRegistrationError(
                        f"{n!r} is already registered in the {self.name} registry by "
                        f"{_qualname(old)} ({self._sites[n]}); cannot register {_qualname(obj)} "
                        f"({site}) under the same name (pass force=True to replace it)")
            for n in names:
                self._modules[n] = obj
                self._sites[n] = site
            return obj

        return _register(module) if module is not None else _register

    # -- look-up ------------------------------------------------------------------------------
    def import_locations(self) -> None:
        """Imports the registry's ``locations`` once (done automatically by every look-up)."""
        if self._imported:
            return
        self._imported = True  # set first: a location may look things up while importing
        try:
            for location in self.locations:
                _import_location(location)
        except BaseException:
            self._imported = False  # report the failure again on the next look-up
            raise

    def get(self, key: str) -> Optional[Any]:
        """Returns the class registered as ``key`` (``'Name'`` or ``'scope.Name'``), or None.

        An unscoped name is searched here, then in the parents; a scoped one in the registry of
        that scope anywhere in the tree (this registry first). A dotted name found in no registry
        is imported as an object path (``'collections.OrderedDict'``, the ``type`` of a
        new-format config), as mmengine does; a module that exists but fails to import raises.
        """
        self.import_locations()
        scope, _, short = key.rpartition(".")
        if not scope:
            return self._get_local_or_parent(key)
        target = self._find_scope(scope)
        found = target._get_local_or_parent(short) if target is not None else None
        if found is None:
            found = import_object(key)
        return found if callable(found) else None

    def _get_local_or_parent(self, key: str) -> Optional[Any]:
        self.import_locations()
        if key in self._modules:
            return self._modules[key]
        return self.parent._get_local_or_parent(key) if self.parent is not None else None

    def _find_scope(self, scope: str) -> Optional["Registry"]:
        root = self
        while root.parent is not None:
            root = root.parent
        for reg in [self, *root._walk()]:
            if reg.scope == scope:
                return reg
        return None

    def _walk(self) -> Iterator["Registry"]:
        yield self
        for child in self.children.values():
            yield from child._walk()

    def lookup(self, key: str, cfg_path: str = "") -> Any:
        """Like :meth:`get`, but an unknown name raises :class:`UnknownTypeError`.

        Args:
            key: the ``type`` string of a cfg.
            cfg_path: dotted path of the cfg node, used as the message prefix.
        """
        obj = self.get(key)
        if obj is not None:
            return obj
        known = sorted({n for reg in self._lineage() for n in reg._modules})
        close = difflib.get_close_matches(key.rpartition(".")[2], known, n=3)
        hint = f" Did you mean: {', '.join(close)}?" if close else ""
        prefix = f"{cfg_path}: " if cfg_path else ""
        err = UnknownTypeError(
            f"{prefix}{key!r} is not in the {self.name} registry (scope {self.scope!r}, "
            f"{len(known)} names known).{hint} If it comes from a plugin, make its module visible, "
            f"e.g. with custom_imports=dict(imports=['your_package.module']) in the config.")
        err.cfg_path = cfg_path
        raise err

    def _lineage(self) -> Iterator["Registry"]:
        reg = self
        while reg is not None:
            reg.import_locations()
            yield reg
            reg = reg.parent

    # -- building -----------------------------------------------------------------------------
    def build(self, cfg, default_args: Optional[dict] = None, cfg_path: Optional[str] = None) -> Any:
        """Builds the component described by ``cfg`` (see :func:`registry.build.build_from_cfg`)."""
        from .build import build_from_cfg  # build imports this module
        return build_from_cfg(cfg, self, default_args, cfg_path=cfg_path)

    # -- container protocol -------------------------------------------------------------------
    @property
    def module_dict(self) -> Dict[str, Any]:
        """A copy of this registry's own ``name -> class`` mapping (not the parents')."""
        self.import_locations()
        return dict(self._modules)

    def __contains__(self, key: str) -> bool:
        return self.get(key) is not None

    def __len__(self) -> int:
        self.import_locations()
        return len(self._modules)

    def __iter__(self) -> Iterator[str]:
        self.import_locations()
        return iter(list(self._modules))

    def __repr__(self) -> str:
        self.import_locations()
        lines = [f"Registry(name={self.name!r}, scope={self.scope!r}, {len(self._modules)} items)"]
        width = max((len(n) for n in self._modules), default=0)
        lines += [f"  {n:<{width}}  {_qualname(obj)}" for n, obj in self._modules.items()]
        return "\n".join(lines)


def _qualname(obj: Callable) -> str:
    return f"{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', repr(obj))}"
