"""Number-typed config entries, checked where the engine reads them.

A value of the wrong type (``train_cfg.max_epochs=abc``, ``true``, ``2.5`` for a count) or out of
range raises a :class:`registry.ConfigError` that names the dotted key and the value, instead of a
``TypeError`` deep inside the loop.
"""
from __future__ import annotations

import math

from registry import ConfigError

_MISSING = object()


def config_int(section, key: str, where: str, default=_MISSING, minimum: int | None = None,
               allow_none: bool = False):
    """``section[key]`` as an ``int`` (booleans and floats are rejected).

    Args:
        section: a dict-like config section (``None`` counts as empty).
        key: the entry's key.
        where: the section's dotted name for the message, e.g. ``'train_cfg'``.
        default: value when the key is absent (absent and no default: an error).
        minimum: smallest allowed value.
        allow_none: ``None`` is a valid value (e.g. "no limit").
    """
    value = _get(section, key, where, default)
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{_name(where, key)} must be an integer{_or_none(allow_none)}, got {value!r}")
    _check_minimum(value, minimum, where, key)
    return value


def config_float(section, key: str, where: str, default=_MISSING, minimum: float | None = None,
                 allow_none: bool = False, exclusive_minimum: bool = False):
    """``section[key]`` as a finite ``float`` (ints accepted, booleans and strings rejected).

    Args are those of :func:`config_int`; ``exclusive_minimum`` makes ``minimum`` itself invalid.
    """
    value = _get(section, key, where, default)
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{_name(where, key)} must be a finite number{_or_none(allow_none)}, got {value!r}")
    if exclusive_minimum and minimum is not None and value <= minimum:
        raise ConfigError(f"{_name(where, key)} must be greater than {minimum:g}, got {value!r}")
    _check_minimum(value, minimum, where, key)
    return float(value)


def config_section(cfg, key: str, where: str = "") -> dict:
    """``cfg[key]`` as a dict (absent or ``None``: empty); another type names the key."""
    value = cfg.get(key) if cfg is not None else None
    if value is None:
        return {}
    if not hasattr(value, "keys"):
        raise ConfigError(f"{_name(where, key)} must be a dict, got {value!r}")
    return dict(value)


def _get(section, key, where, default):
    value = (section or {}).get(key, _MISSING)
    if value is _MISSING:
        if default is _MISSING:
            raise ConfigError(f"{_name(where, key)} is missing")
        return default
    return value


def _check_minimum(value, minimum, where, key):
    if minimum is not None and value < minimum:
        raise ConfigError(f"{_name(where, key)} must be at least {minimum}, got {value!r}")


def _name(where: str, key: str) -> str:
    return f"config key {where + '.' if where else ''}{key}"


def _or_none(allow_none: bool) -> str:
    return " or None" if allow_none else ""
