"""The error types of the registry and config machinery.

* :class:`ConfigError` (a :class:`ValueError`) is *the* config error: a config file that cannot be
  read, parsed or merged, a bad ``--cfg-options`` string, a malformed cfg node handed to
  ``build``. Catch it to report a user mistake in a config.
* :class:`RegistryError` (a :class:`KeyError`) is raised by registry look-ups and registrations;
  :class:`UnknownTypeError` (a ``type`` that no registry knows) is both a ``RegistryError`` and a
  ``ConfigError``.
* Each config error that mmengine raises as a builtin class is also an instance of that class, so
  code written for mmengine keeps catching it: :class:`ConfigKeyError` (a missing environment
  variable, a key in two bases, a reserved key), :class:`ConfigTypeError` (a dict merged over a
  non-dict), :class:`ConfigFileNotFoundError` (a missing file or base), :class:`ConfigImportError`
  (a failed custom import), :class:`ConfigSyntaxError`, and :class:`ConfigParsingError` (a
  ``RuntimeError``, as mmengine's: mixed config formats, a malformed ``read_base`` block).
* :class:`BuildError` marks an exception raised while building a cfg node; it carries the node's
  dotted config path (``cfg_path``). See :func:`registry.build.build_from_cfg`.
"""


class _PlainMessage:
    """Mix-in: ``str(err)`` is the message itself (``KeyError`` would quote it)."""

    def __str__(self) -> str:
        return str(self.args[0]) if len(self.args) == 1 else super().__str__()


class ConfigError(_PlainMessage, ValueError):
    """A config (file, text, option string or cfg node) is invalid; the message says where."""


class ConfigKeyError(ConfigError, KeyError):
    """A config error that mmengine reports as a ``KeyError``."""


class ConfigTypeError(ConfigError, TypeError):
    """A config error that mmengine reports as a ``TypeError``."""


class ConfigFileNotFoundError(ConfigError, FileNotFoundError):
    """A config file or base that does not exist (mmengine: ``FileNotFoundError``)."""


class ConfigImportError(ConfigError, ImportError):
    """A module a config needs could not be imported (mmengine: ``ImportError``)."""


class ConfigModuleNotFoundError(ConfigImportError, ModuleNotFoundError):
    """A package named by a config (``'pkg::path'`` base) is not installed."""


class ConfigSyntaxError(ConfigError, SyntaxError):
    """A ``.py`` config that does not parse (mmengine: ``SyntaxError``)."""


class ConfigParsingError(ConfigError, RuntimeError):
    """A config structure mmengine refuses with its ``ConfigParsingError`` (a ``RuntimeError``)."""


class RegistryError(_PlainMessage, KeyError):
    """A registry look-up or registration failed."""


class DuplicateRegistrationError(RegistryError):
    """A name is registered twice in one registry (the message names both registration sites)."""


class BuildError(_PlainMessage, Exception):
    """Raised while building a cfg node; ``cfg_path`` is the dotted path of the failing node.

    When a component's constructor fails, the raised error is an instance of both ``BuildError``
    and the original exception's class (so ``except TypeError`` still catches a bad keyword), with
    the original chained as ``__cause__``.
    """

    cfg_path: str = ""


class UnknownTypeError(BuildError, RegistryError, ConfigError):
    """A cfg names a ``type`` that is not registered (message: registry, scope, close matches)."""


class BuildFailedError(BuildError, RuntimeError):
    """Fallback when the original exception class cannot be re-instantiated with a new message."""
