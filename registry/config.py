"""``Config``: an mmengine-style config (files with ``_base_`` inheritance, attribute access)."""
import copy
import importlib
import os
import warnings
from typing import Any, Iterator, Optional

from .config_dict import ConfigDict
from .config_loader import CUSTOM_IMPORTS_KEY, LoadOptions, load_file, load_text, merge_custom_imports, split_imports
from .errors import ConfigError, ConfigImportError, ConfigKeyError, ConfigTypeError
from .formats import dump_json, dump_yaml
from .merge import merge_into, set_by_dotted_keys
from .pretty import format_config

RESERVED_KEYS = ("filename", "text", "pretty_text", "env_variables")  # Config's own attributes


class Config:
    """A config: a :class:`ConfigDict` of the merged content plus the file it came from.

    ``cfg.model.backbone.depth``, ``cfg['model']``, ``'model' in cfg``, iteration over keys and
    ``cfg == {...}`` all act on the content. See :mod:`registry.config_loader` for the file
    semantics (``_base_``, ``{{_base_.x}}``, ``_delete_``, predefined and environment variables,
    ``custom_imports``) and :mod:`registry.new_format` for new-format files (``read_base()``, lazy
    imports). The constructor and ``fromfile`` take mmengine's arguments in mmengine's order.

    Args:
        cfg_dict: the content (a mapping); None for an empty config.
        cfg_text: the source text; by default the text of ``filename`` if that file exists.
        filename: the file it was read from, if any.
        env_variables: the environment variables substituted while reading it.
        format_python_code: accepted for mmengine compatibility; ``pretty_text`` is always
            formatted by :mod:`registry.pretty` (no yapf).
        text: the former name of ``cfg_text`` (keyword only), still accepted.

    Raises:
        ConfigTypeError: ``cfg_dict`` is not a mapping.
        ConfigKeyError: ``cfg_dict`` has a key reserved for an attribute of Config
            (``filename``, ``text``, ``pretty_text``, ``env_variables``).
    """

    def __init__(self, cfg_dict: Optional[dict] = None, cfg_text: Optional[str] = None,
                 filename: Optional[str] = None, env_variables: Optional[dict] = None,
                 format_python_code: bool = True, *, text: Optional[str] = None):
        cfg_text = text if cfg_text is None else cfg_text
        if cfg_dict is None:
            cfg_dict = {}
        if not isinstance(cfg_dict, dict):
            raise ConfigTypeError(f"a Config is made from a dict, got {type(cfg_dict).__name__}")
        reserved = [key for key in RESERVED_KEYS if key in cfg_dict]
        if reserved:
            raise ConfigKeyError(f"{filename or '<config>'}: {reserved[0]!r} is reserved for an "
                                 f"attribute of Config (reserved: {', '.join(RESERVED_KEYS)}); "
                                 f"rename the key")
        filename = None if filename is None else str(filename)
        if cfg_text is None and filename is not None and os.path.isfile(filename):
            with open(filename, encoding="utf-8") as f:
                cfg_text = f.read()
        object.__setattr__(self, "_cfg_dict", ConfigDict(cfg_dict))
        object.__setattr__(self, "_filename", filename)
        object.__setattr__(self, "_text", cfg_text or "")
        object.__setattr__(self, "_env_variables", dict(env_variables or {}))

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def fromfile(cls, filename, use_predefined_variables: bool = True,
                 import_custom_modules: bool = True, use_environment_variables: bool = True,
                 lazy_import: Optional[bool] = None, format_python_code: bool = True) -> "Config":
        """Reads a ``.py``, ``.yaml``/``.yml`` or ``.json`` config with its bases.

        Args:
            filename: path of the config file.
            use_predefined_variables: substitute ``{{fileDirname}}`` and friends.
            import_custom_modules: import the modules listed in ``custom_imports``.
            use_environment_variables: substitute ``{{$NAME:default}}``.
            lazy_import: read a ``.py`` file as new-format (True) or classic (False); None decides
                from the file (:func:`registry.new_format.is_new_format`).
            format_python_code: accepted for mmengine compatibility (see the class).

        Raises:
            ConfigError: the file or one of its bases is missing or invalid, or a custom import
                failed (the message shows the original exception, which is chained).
        """
        options = LoadOptions(use_predefined_variables, use_environment_variables, lazy_import)
        content = load_file(filename, options)
        with open(os.path.expanduser(str(filename)), encoding="utf-8") as f:
            text = f.read()
        cfg = cls(content, cfg_text=text, filename=str(filename), env_variables=options.env_variables)
        if import_custom_modules:
            cfg.import_custom_modules()
        return cfg

    @classmethod
    def fromstring(cls, text: str, file_format: str, import_custom_modules: bool = True) -> "Config":
        """A config from ``text`` in ``file_format`` (``'.py'``, ``'yaml'``, ``'.json'``...).

        ``_base_`` paths are relative to the current directory, and the predefined variables
        describe a file named ``<string>`` there.
        """
        options = LoadOptions()
        content = load_text(text, file_format, options)
        cfg = cls(content, cfg_text=text, env_variables=options.env_variables)
        if import_custom_modules:
            cfg.import_custom_modules()
        return cfg

    def import_custom_modules(self) -> None:
        """Imports the modules named in ``custom_imports`` (so that they register components).

        Raises:
            ConfigImportError: an import raised an ImportError and ``allow_failed_imports`` is
                not set (with it set, a warning); ConfigError: an import raised anything else
                (never tolerated, as in mmengine). The real exception is chained.
        """
        spec = self._cfg_dict.get(CUSTOM_IMPORTS_KEY)
        if not spec:
            return
        modules, allow_failed = split_imports(merge_custom_imports(spec, None, self._where()))
        for module in modules:
            try:
                importlib.import_module(module)
            except Exception as e:
                message = (f"{self._where()}: custom_imports: importing {module!r} failed with "
                           f"{type(e).__name__}: {e}")
                if not isinstance(e, ImportError):
                    raise ConfigError(message) from e
                if not allow_failed:
                    raise ConfigImportError(message) from e
                warnings.warn(message + " (skipped: allow_failed_imports=True)", stacklevel=2)

    def _where(self) -> str:
        return self._filename or "<config>"

    # -- content ------------------------------------------------------------------------------
    @property
    def filename(self) -> Optional[str]:
        """The file the config was read from (None if built from a dict or a string)."""
        return self._filename

    @property
    def text(self) -> str:
        """The source text of the config file (without its bases)."""
        return self._text

    @property
    def env_variables(self) -> dict:
        """``{name: value}`` of the environment variables substituted while reading the file."""
        return dict(self._env_variables)

    def to_dict(self) -> dict:
        """The content as plain dicts, lists and tuples (a deep copy)."""
        return self._cfg_dict.to_dict()

    def merge_from_dict(self, options: dict, allow_list_keys: bool = True) -> None:
        """Merges dotted-key options into the config, in place.

        ``{'model.backbone.depth': 50, 'pipeline.0.type': 'Load'}``: parents are created as
        needed, a dict value merges into the existing dict (``_delete_=True`` replaces it), and
        with ``allow_list_keys`` an integer part indexes a list or tuple.

        Raises:
            ConfigError: a key is malformed, an index is out of range, or a key passes through a
                value that is not a dict/list (the message names the path).
        """
        if not isinstance(options, dict):
            raise ConfigError(f"options must be a dict of 'dotted.key': value, got {options!r}")
        nested = set_by_dotted_keys(options)
        object.__setattr__(self, "_cfg_dict", merge_into(nested, self._cfg_dict, allow_list_keys))

    # -- output -------------------------------------------------------------------------------
    @property
    def pretty_text(self) -> str:
        """The content as a ``.py`` config (``key = value`` lines); loading it gives it back."""
        return format_config(self._cfg_dict)

    def to_text(self, file_format: str = ".py") -> str:
        """The config as text in ``file_format`` (``'.py'``, ``'yaml'``, ``'.yml'``, ``'json'``).

        JSON writes tuples as lists (it has no tuples); .py and YAML (``!tuple``) keep them.
        """
        ext = file_format if file_format.startswith(".") else "." + file_format
        if ext == ".py":
            return self.pretty_text
        if ext in (".yaml", ".yml"):
            return dump_yaml(self._cfg_dict)
        if ext == ".json":
            return dump_json(self._cfg_dict)
        raise ConfigError(f"cannot write a config as {file_format!r}; use .py, .yaml or .json")

    def dump(self, file: Optional[str] = None) -> str:
        """Writes the config to ``file`` in the format of its extension and returns the text.

        Without ``file`` only the text is returned, in the format of the source file (.py if
        none). Loading a dump gives back an equal config (up to tuples in JSON).
        """
        target = str(file) if file is not None else (self._filename or "config.py")
        text = self.to_text(os.path.splitext(target)[1] or ".py")
        if file is not None:
            with open(target, "w", encoding="utf-8") as f:
                f.write(text)
        return text

    # -- mapping protocol -----------------------------------------------------------------------
    def __getattr__(self, name: str) -> Any:
        cfg_dict = self.__dict__.get("_cfg_dict")
        if cfg_dict is None:  # during copy/unpickling, before __init__
            raise AttributeError(name)
        return getattr(cfg_dict, name)

    def __setattr__(self, name: str, value: Any) -> None:
        self._cfg_dict[name] = value

    def __delattr__(self, name: str) -> None:
        delattr(self._cfg_dict, name)

    def __getitem__(self, key):
        return self._cfg_dict[key]

    def __setitem__(self, key, value) -> None:
        self._cfg_dict[key] = value

    def __delitem__(self, key) -> None:
        del self._cfg_dict[key]

    def __contains__(self, key) -> bool:
        return key in self._cfg_dict

    def __iter__(self) -> Iterator:
        return iter(self._cfg_dict)

    def __len__(self) -> int:
        return len(self._cfg_dict)

    def __eq__(self, other) -> bool:
        if isinstance(other, Config):
            return self._cfg_dict == other._cfg_dict
        if isinstance(other, dict):
            return self._cfg_dict == other
        return NotImplemented

    __hash__ = None

    def __copy__(self) -> "Config":
        return Config(self._cfg_dict.copy(), self._text, self._filename, self._env_variables)

    copy = __copy__  # a Config, as mmengine's (not the ConfigDict of the content)

    def __deepcopy__(self, memo) -> "Config":
        return Config(copy.deepcopy(self._cfg_dict, memo), self._text, self._filename,
                      self._env_variables)

    def __repr__(self) -> str:
        return f"Config(filename={self._filename!r}): {dict(self._cfg_dict)!r}"
