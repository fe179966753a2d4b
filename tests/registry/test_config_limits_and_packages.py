"""Hostile config data is refused quickly; YAML tuple tags; 'pkg::path' bases; dotted types."""
import textwrap

import pytest
import yaml

from registry import Config, ConfigError, Registry
from registry.errors import ConfigFileNotFoundError, ConfigModuleNotFoundError
from registry.limits import MAX_DEPTH, MAX_VALUES

BILLION_LAUGHS = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 9)}]\n" for i in range(8))


def write(tmp_path, name, text):
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text))
    return str(path)


def test_yaml_alias_bomb_is_refused_at_once(tmp_path):
    path = write(tmp_path, "bomb.yaml", BILLION_LAUGHS)  # 9**9 = 387M strings once expanded
    with pytest.raises(ConfigError, match=f"bomb.yaml: the config expands to more than {MAX_VALUES:,}"):
        Config.fromfile(path)
    small = write(tmp_path, "aliases.yaml", "a: &a [1, 2]\nb: *a\nc: [*a, *a]\n")  # plain aliases load
    assert Config.fromfile(small).to_dict() == dict(a=[1, 2], b=[1, 2], c=[[1, 2], [1, 2]])


def test_recursive_yaml_alias_is_refused(tmp_path):
    path = write(tmp_path, "loop.yaml", "a: &a [1, *a]\n")
    with pytest.raises(ConfigError, match="loop.yaml: the config data contains itself"):
        Config.fromfile(path)


@pytest.mark.parametrize("suffix", [".yaml", ".json", ".py"])
def test_5000_deep_data_is_a_config_error(tmp_path, suffix):
    if suffix == ".json":
        text = '{"a": ' * 5000 + "1" + "}" * 5000
    elif suffix == ".yaml":
        text = "a: " + "[" * 5000 + "]" * 5000 + "\n"
    else:  # literals nest only ~200 deep in Python source; a loop builds the rest
        text = "d = {}\nfor _ in range(5000):\n    d = {'a': d}\n"
    path = write(tmp_path, "deep" + suffix, text)
    with pytest.raises(ConfigError, match=r"deep\.(yaml|json|py): .*nested (too deeply|deeper than)"):
        Config.fromfile(path)
    deep_literal = write(tmp_path, "literal.py", "d = " + "dict(a=" * 5000 + "1" + ")" * 5000 + "\n")
    with pytest.raises(ConfigError, match="literal.py"):
        Config.fromfile(deep_literal)


def test_depth_at_the_limit_loads(tmp_path):
    path = write(tmp_path, "ok.json", '{"a": ' * (MAX_DEPTH - 1) + "1" + "}" * (MAX_DEPTH - 1))
    node = Config.fromfile(path).to_dict()
    for _ in range(MAX_DEPTH - 1):
        node = node["a"]
    assert node == 1


def test_yaml_reads_both_tuple_tags_and_no_other_python_tag(tmp_path):
    path = write(tmp_path, "t.yaml", "a: !!python/tuple [1, 2]\nb: !tuple [3]\n")
    assert Config.fromfile(path).to_dict() == dict(a=(1, 2), b=(3,))
    assert "!!python/tuple" in Config(dict(a=(1, 2))).to_text(".yaml")
    # A reader that knows the standard tuple tag (as mmengine's does) and no other Python tag gets
    # the tuples back: our dump uses nothing else.
    class TupleOnlyLoader(yaml.SafeLoader):
        pass

    TupleOnlyLoader.add_constructor("tag:yaml.org,2002:python/tuple",
                                    lambda loader, node: tuple(loader.construct_sequence(node, deep=True)))
    text = Config(dict(a=(1, (2,)))).to_text(".yaml")
    assert yaml.load(text, Loader=TupleOnlyLoader) == dict(a=(1, (2,)))
    evil = write(tmp_path, "evil.yaml", "a: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(ConfigError, match="evil.yaml: invalid YAML"):
        Config.fromfile(evil)


def test_package_scoped_bases(tmp_path, monkeypatch):
    write(tmp_path, "site/dort_i17_mim/__init__.py", "raise RuntimeError('must not be imported')\n")
    write(tmp_path, "site/dort_i17_mim/.mim/configs/_base_/runtime.py",
          "seed = 1\nmodel = dict(type='Det', neck=dict(type='FPN'))\nhooks = [dict(type='H')]\n")
    write(tmp_path, "site/dort_i17_src/configs/_base_/data.py", "data = dict(root='x')\n")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    child = write(tmp_path, "c.py", """
        _base_ = ['dort_i17_mim::_base_/runtime.py', 'dort_i17_src::_base_/data.py']
        seed = 2
        """)
    assert Config.fromfile(child).to_dict() == dict(  # as mmengine: _scope_ on the outer typed dicts
        seed=2, model=dict(type="Det", neck=dict(type="FPN"), _scope_="dort_i17_mim"),
        hooks=[dict(type="H", _scope_="dort_i17_mim")], data=dict(root="x"))
    missing_pkg = write(tmp_path, "d.py", "_base_ = 'dort_i17_absent::_base_/x.py'\n")
    with pytest.raises(ConfigModuleNotFoundError, match="d.py: package 'dort_i17_absent' is not installed"):
        Config.fromfile(missing_pkg)
    missing_file = write(tmp_path, "e.py", "_base_ = 'dort_i17_mim::_base_/nope.py'\n")
    with pytest.raises(ConfigFileNotFoundError,
                       match=r"e.py: base config 'dort_i17_mim::_base_/nope.py' not found"):
        Config.fromfile(missing_file)


def test_unregistered_dotted_types_are_imported():
    registry = Registry("thing", scope="i17_limits")
    assert registry.get("collections.OrderedDict").__name__ == "OrderedDict"
    assert registry.get("collections.NoSuchThing") is None and registry.get("dort_i17_absent.X") is None
    assert registry.get("collections.abc") is None  # a module is not a type
    assert registry.build(dict(type="fractions.Fraction", numerator=3, denominator=4)) == 0.75
    with pytest.raises(ConfigError, match="'collections.Nope' is not in the thing registry"):
        registry.build(dict(type="collections.Nope"))


def test_a_foreign_parent_registry_is_refused_at_construction():
    class OtherRegistry:
        children = {}
    with pytest.raises(TypeError, match="must be a registry.Registry.*cannot be a parent"):
        Registry("child", parent=OtherRegistry())
