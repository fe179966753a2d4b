"""String registries and mmengine-style configs, with no torch dependency.

Public API: :class:`Registry`, :func:`build_from_cfg`, :class:`Config`, :class:`ConfigDict`,
:class:`LazyImport` (an imported name of a new-format config), :func:`parse_cfg_options`,
:class:`CfgOptionsAction` and the errors of :mod:`registry.errors` (:class:`ConfigError`, a
``ValueError``, is the one config error type; its subclasses are also mmengine's classes).
"""
from .build import build_from_cfg
from .cfg_options import CfgOptionsAction, parse_cfg_options
from .config import Config
from .config_dict import ConfigDict
from .errors import (
    BuildError,
    ConfigError,
    ConfigFileNotFoundError,
    ConfigImportError,
    ConfigKeyError,
    ConfigModuleNotFoundError,
    ConfigParsingError,
    ConfigSyntaxError,
    ConfigTypeError,
    DuplicateRegistrationError,
    RegistryError,
    UnknownTypeError,
)
from .lazy_import import LazyImport
from .registry import Registry

__all__ = ["Registry", "build_from_cfg", "Config", "ConfigDict", "LazyImport", "parse_cfg_options",
           "CfgOptionsAction", "ConfigError", "ConfigKeyError", "ConfigTypeError",
           "ConfigFileNotFoundError", "ConfigImportError", "ConfigModuleNotFoundError",
           "ConfigSyntaxError", "ConfigParsingError", "RegistryError", "DuplicateRegistrationError",
           "UnknownTypeError", "BuildError"]
