"""Config files inside installed packages: ``'pkg::path'`` bases and ``from pkg.x import *``.

As mmengine, a ``'mmdet3d::_base_/default_runtime.py'`` base is looked up in the package's
``.mim/configs`` folder (where ``mim`` installs configs); unlike mmengine, the package's own
``configs`` folder is tried next (a package that ships its configs inside itself, or a source
checkout installed in development mode), and any importable package may be named (mmengine
accepts only the OpenMMLab packages it knows). The package is found without being imported.
"""
import importlib.util
import os
import re
from typing import Tuple

from .errors import ConfigError, ConfigFileNotFoundError, ConfigModuleNotFoundError

CONFIG_FOLDERS = (os.path.join(".mim", "configs"), "configs")
_SCOPED = re.compile(r"(\w+)::(.+)")


def package_folder(package: str, where: str) -> str:
    """The folder of the installed top-level package ``package``.

    Raises:
        ConfigModuleNotFoundError: no such package is installed (the message names ``where``).
    """
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        raise ConfigModuleNotFoundError(f"{where}: package {package!r} is not installed (install it, "
                                        f"or use a path relative to the config file)")
    if spec.submodule_search_locations:
        return list(spec.submodule_search_locations)[0]
    return os.path.dirname(spec.origin)


def scoped_config_file(base: str, where: str) -> Tuple[str, str]:
    """(path, scope) of a ``'pkg::relative/path.py'`` base named in ``where``.

    Raises:
        ConfigError: malformed; ConfigModuleNotFoundError: the package is not installed;
            ConfigFileNotFoundError: the package has no such config.
    """
    match = _SCOPED.fullmatch(base)
    if match is None or "::" in match.group(2):
        raise ConfigError(f"{where}: a package base must read 'package::path/to/config.py', "
                          f"got {base!r}")
    package, relative = match.groups()
    folder = package_folder(package, where)
    candidates = [os.path.join(folder, sub, relative) for sub in CONFIG_FOLDERS]
    for path in candidates:
        if os.path.isfile(path):
            return os.path.normpath(path), package
    raise ConfigFileNotFoundError(f"{where}: base config {base!r} not found (looked for "
                                  f"{' and '.join(candidates)})")
