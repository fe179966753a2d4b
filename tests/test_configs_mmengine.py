"""Every .py config under configs/ (and the feature configs of tests/registry/configs/, classic and
new-format) loads with mmengine.Config.fromfile to the same content as with ours; the Config API
and the exception classes match mmengine's (cases of mmengine's own test_config.py).

Deliberate differences: ``custom_imports`` is merged across inheritance by us and replaced by
mmengine, so there we only require mmengine's imports to be among ours. A ``_delete_=True`` under
a key that no base defines is dropped by us but kept by mmengine (which then passes it on as a
constructor argument): such a config fails here, and the fix is to remove that ``_delete_``.
"""
import textwrap
import warnings
from pathlib import Path

import pytest

from registry import Config, ConfigError

mmengine = pytest.importorskip("mmengine")  # the test extra installs mmengine-lite

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / "configs").rglob("*.py")) + sorted((ROOT / "tests/registry/configs").rglob("*.py"))


def canonical(value):
    """A form whose equality is strict about types (1 != 1.0 != True, list != tuple)."""
    if isinstance(value, dict):
        return ("dict", sorted(((repr(k), canonical(v)) for k, v in value.items())))
    if isinstance(value, (list, tuple)):
        return (type(value).__name__, [canonical(v) for v in value])
    return (type(value).__name__, value)


def test_there_are_configs_to_compare():
    assert any(p.parts[-2] == "_base_" for p in CONFIGS) and len(CONFIGS) >= 3
    assert sum("read_base" in p.read_text() for p in CONFIGS) >= 4  # new-format ones too


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: str(p.relative_to(ROOT)))
def test_config_matches_mmengine(path):
    ours = Config.fromfile(str(path), import_custom_modules=False).to_dict()
    theirs = mmengine.Config.fromfile(str(path), import_custom_modules=False).to_dict()
    ours_imports = ours.pop("custom_imports", {}).get("imports", [])
    theirs_imports = theirs.pop("custom_imports", {}).get("imports", [])
    assert set(theirs_imports) <= set(ours_imports)
    assert canonical(ours) == canonical(theirs)


def write(tmp_path, name, text):
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text))
    return str(path)


def both_raise(expected, load):
    """Runs ``load(ConfigClass)`` for mmengine's Config and ours; returns our exception.

    Both must raise an instance of ``expected`` (mmengine's class); ours is also a ConfigError.
    """
    with pytest.raises(expected):
        load(mmengine.Config)
    with pytest.raises(expected) as ours:
        load(Config)
    assert isinstance(ours.value, ConfigError)
    return ours.value


def test_error_classes_match_mmengine(tmp_path, monkeypatch):
    monkeypatch.delenv("DORT_I17_UNSET", raising=False)
    write(tmp_path, "a.py", "x = dict(a=1)\n")
    write(tmp_path, "b.py", "x = dict(b=2)\n")
    write(tmp_path, "scalar.py", "x = 3\n")
    cases = {
        "two_bases.py": (KeyError, "_base_ = ['a.py', 'b.py']\n", "defined by two of its bases"),
        "dict_over_int.py": (TypeError, "_base_ = 'scalar.py'\nx = dict(a=1)\n", "is a dict in the child"),
        "missing_base.py": (FileNotFoundError, "_base_ = 'nope.py'\n", "not found"),
        "env.py": (KeyError, "y = '{{$DORT_I17_UNSET:}}'\n", "DORT_I17_UNSET"),
        "reserved.py": (KeyError, "filename = 3\n", "reserved"),
        "base_ref.py": (KeyError, "_base_ = 'a.py'\ny = {{_base_.nope}}\n", "has no key 'nope'"),
        "syntax.py": (SyntaxError, "x = (\n", "syntax error"),
    }
    for name, (expected, text, message) in cases.items():
        path = write(tmp_path, name, text)
        error = both_raise(expected, lambda cls: cls.fromfile(path))
        assert message in str(error) and name in str(error), (name, str(error))
    error = both_raise(FileNotFoundError, lambda cls: cls.fromfile(str(tmp_path / "absent.py")))
    assert "absent.py" in str(error)
    both_raise(TypeError, lambda cls: cls([1]))
    both_raise(KeyError, lambda cls: cls(dict(pretty_text=1)))


def test_mixing_config_formats_is_refused_like_mmengine(tmp_path):
    write(tmp_path, "new.py", "from mmengine.config import read_base\nwith read_base():\n"
                              "    from .plain import *\ny = 2\n")
    write(tmp_path, "plain.py", "x = 1\n")  # no _base_: a valid base of both formats
    classic_over_new = write(tmp_path, "classic.py", "_base_ = 'new.py'\nz = 3\n")
    new_over_classic = write(tmp_path, "new2.py", "from mmengine.config import read_base\n"
                                                  "with read_base():\n    from .classic import *\n")
    assert Config.fromfile(str(tmp_path / "new.py")) == mmengine.Config.fromfile(str(tmp_path / "new.py")).to_dict()
    for path in (classic_over_new, new_over_classic):
        error = both_raise(RuntimeError, lambda cls: cls.fromfile(path))  # mmengine's ConfigParsingError
        assert "cannot be mixed" in str(error)


def test_fromfile_constructor_and_copy_follow_mmengine(tmp_path, monkeypatch):
    monkeypatch.setenv("DORT_I17_WORKERS", "3")
    path = write(tmp_path, "v.py", "name = '{{fileBasename}}'\nworkers = {{'$DORT_I17_WORKERS:1'}}\n")
    for cls in (Config, mmengine.Config):
        positional = cls.fromfile(path, False)  # the second argument is use_predefined_variables
        assert positional.name == "{{fileBasename}}" and positional.workers == 3
        cfg = cls.fromfile(path)
        assert cfg.name == "v.py" and cfg.env_variables == {"DORT_I17_WORKERS": "3"}
        copied = cfg.copy()
        assert type(copied) is cls and copied.filename == path and copied.to_dict() == cfg.to_dict()
        copied.name = "changed"
        assert cfg.name == "v.py"
        assert cls(dict(a=1), filename=path).text == open(path).read()
        assert cls(dict(a=1), "text").text == "text"  # the second argument is cfg_text


def test_deprecation_key_warns_and_is_removed(tmp_path):
    write(tmp_path, "old.py", "_deprecation_ = dict(expected='new.py', reference='https://x')\ny = 1\n")
    child = write(tmp_path, "child.py", "_base_ = 'old.py'\nz = 2\n")
    for cls in (Config, mmengine.Config):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert cls.fromfile(child).to_dict() == dict(y=1, z=2)
        messages = [str(w.message) for w in caught if w.category is DeprecationWarning]
        assert any("old.py will be deprecated" in m and "Please use new.py" in m for m in messages)


def test_allow_failed_imports_tolerates_only_import_errors(tmp_path, monkeypatch):
    write(tmp_path, "dort_i17_broken_plugin.py", "raise RuntimeError('plugin bug')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    path = write(tmp_path, "c.py", "custom_imports = dict(imports=['dort_i17_broken_plugin', "
                                   "'dort_i17_absent_plugin'], allow_failed_imports=True)\n")
    with pytest.raises(RuntimeError, match="plugin bug"):
        mmengine.Config.fromfile(path)
    with pytest.raises(ConfigError, match="plugin bug") as ours:
        Config.fromfile(path)
    assert isinstance(ours.value.__cause__, RuntimeError)
    absent = write(tmp_path, "d.py", "custom_imports = dict(imports=['dort_i17_absent_plugin'])\n")
    both_raise(ImportError, lambda cls: cls.fromfile(absent))
    tolerated = write(tmp_path, "e.py", "custom_imports = dict(imports=['dort_i17_absent_plugin'], "
                                        "allow_failed_imports=True)\nx = 1\n")
    with pytest.warns(UserWarning, match="dort_i17_absent_plugin"):
        assert Config.fromfile(tolerated).x == 1
    assert mmengine.Config.fromfile(tolerated).x == 1


@pytest.mark.parametrize("suffix", [".py", ".yaml", ".json"])
def test_dumps_cross_over_both_ways(tmp_path, suffix):
    """Each side loads the other's dump of configs with tuples, nested lists and None."""
    source = write(tmp_path, "src.py", """
        model = dict(type='A', sizes=(1, (2, 3)), stages=[[1, 2], (4,)], norm=None, ratio=0.5)
        pipeline = [dict(type='Load', keys=('img', 'points')), dict(type='Pack')]
        """)
    ours_dump, theirs_dump = str(tmp_path / f"ours{suffix}"), str(tmp_path / f"theirs{suffix}")
    Config.fromfile(source).dump(ours_dump)
    mmengine.Config.fromfile(source).dump(theirs_dump)
    expected = Config.fromfile(source).to_dict()
    if suffix == ".json":  # JSON has no tuples: both write lists
        expected = Config.fromstring(Config(expected).to_text(".json"), ".json").to_dict()
    for dump in (ours_dump, theirs_dump):
        assert canonical(Config.fromfile(dump).to_dict()) == canonical(expected)
        assert canonical(mmengine.Config.fromfile(dump).to_dict()) == canonical(expected)


def test_integer_keys_json_is_refused_and_yaml_keeps_them(tmp_path):
    cfg = Config(dict(class_weights={1: 0.5, 2: 2.0}))
    with pytest.raises(ConfigError, match=r"class_weights.1: JSON keys must be strings.*'1'"):
        cfg.dump(str(tmp_path / "w.json"))
    mmengine.Config(cfg.to_dict()).dump(str(tmp_path / "m.json"))  # mmengine writes "1"
    assert Config.fromfile(str(tmp_path / "m.json")).class_weights == {"1": 0.5, "2": 2.0}
    cfg.dump(str(tmp_path / "w.yaml"))
    for cls in (Config, mmengine.Config):
        assert cls.fromfile(str(tmp_path / "w.yaml")).to_dict() == cfg.to_dict()


def test_new_format_dump_is_mmengines_text_format(tmp_path):
    """The dump of a new-format config is a classic config with dotted types, in both."""
    path = str(ROOT / "tests/registry/configs/new_format/features.py")
    for cls in (Config, mmengine.Config):
        out = str(tmp_path / f"{cls.__module__.split('.')[0]}.py")
        cls.fromfile(path).dump(out)
        text = open(out).read()
        assert "type='torch.optim.AdamW'" in text and "read_base" not in text
        for loader in (Config, mmengine.Config):
            assert canonical(loader.fromfile(out).to_dict()) == canonical(Config.fromfile(path).to_dict())


def test_new_format_types_build_through_both_registries():
    """A dotted type (the dump of a lazy import) builds from our registry as from mmengine's."""
    from registry import Registry
    cfg = dict(type="collections.OrderedDict", a=1)
    ours = Registry("thing", scope="dort_i17_test")
    theirs = mmengine.Registry("thing", scope="dort_i17_test")
    assert ours.build(dict(cfg)) == theirs.build(dict(cfg)) == {"a": 1}
    new_format = Config.fromfile(str(ROOT / "tests/registry/configs/new_format/_base_/runtime.py"))
    hooks = new_format.default_hooks.to_dict()
    assert ours.build(hooks) == theirs.build(mmengine.Config(dict(h=hooks)).h) == dict(
        logger=dict(interval=10), checkpoint=dict(interval=1))
    with pytest.raises(TypeError, match="mmengine Registry cannot be a parent"):
        Registry("child", parent=theirs)
