"""``ConfigDict``: a dict whose keys are also attributes (``cfg.model.backbone.depth``)."""
import copy
import difflib
from typing import Any


class ConfigDict(dict):
    """A ``dict`` with attribute access; nested dicts (also inside lists/tuples) become ConfigDicts.

    It compares equal to a plain dict with the same content. Dict methods (``keys``, ``items``,
    ``pop``...) win over keys of the same name: use ``cfg['items']`` for those.
    """

    def __init__(self, *args, **kwargs):
        super().__init__()
        for key, value in dict(*args, **kwargs).items():
            self[key] = value

    def __setitem__(self, key, value):
        super().__setitem__(key, to_config_dict(value))

    def __getattr__(self, name: str) -> Any:
        try:
            return self[name]
        except KeyError:
            close = difflib.get_close_matches(name, [k for k in self if isinstance(k, str)], n=3)
            hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
            raise AttributeError(f"the config has no key {name!r}{hint}") from None

    def __setattr__(self, name: str, value: Any) -> None:
        self[name] = value

    def __delattr__(self, name: str) -> None:
        try:
            del self[name]
        except KeyError:
            raise AttributeError(f"the config has no key {name!r}") from None

    def setdefault(self, key, default=None):
        if key not in self:
            self[key] = default
        return self[key]

    def update(self, *args, **kwargs) -> None:
        for key, value in dict(*args, **kwargs).items():
            self[key] = value

    def merge(self, other: dict) -> None:
        """Merges ``other`` into this dict in place, as a child config merges into its base.

        Dict values merge recursively (``_delete_=True`` replaces instead, at any level), anything
        else replaces: mmengine's ``ConfigDict.merge``, used by new-format configs (see
        :func:`registry.merge.merge_over`).
        """
        from .merge import merge_over  # merge imports this module
        merged = merge_over(dict(other), self)
        dict.clear(self)
        self.update(merged)

    def copy(self) -> "ConfigDict":
        return ConfigDict(self)

    def __copy__(self) -> "ConfigDict":
        return self.copy()

    def __deepcopy__(self, memo) -> "ConfigDict":
        out = ConfigDict()
        memo[id(self)] = out
        for key, value in self.items():
            dict.__setitem__(out, copy.deepcopy(key, memo), copy.deepcopy(value, memo))
        return out

    def __reduce__(self):
        return (ConfigDict, (dict(self),))

    def to_dict(self) -> dict:
        """A deep copy made of plain dicts, lists and tuples."""
        return to_plain(self)


def to_config_dict(value: Any) -> Any:
    """``value`` with every dict (nested in lists and tuples too) turned into a ConfigDict."""
    if isinstance(value, dict) and not isinstance(value, ConfigDict):
        return ConfigDict(value)
    if isinstance(value, list):
        return [to_config_dict(v) for v in value]
    if isinstance(value, tuple) and type(value) is tuple:
        return tuple(to_config_dict(v) for v in value)
    return value


def to_plain(value: Any) -> Any:
    """``value`` with every dict turned into a plain ``dict`` (a deep copy of the containers).

    A ``str`` subclass (the :class:`~registry.lazy_import.LazyImport` of a new-format config)
    becomes a plain ``str``.
    """
    if isinstance(value, str):
        return str(value)
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [to_plain(v) for v in value]
    if isinstance(value, tuple) and type(value) is tuple:
        return tuple(to_plain(v) for v in value)
    return value
