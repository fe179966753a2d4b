"""New-format configs (read_base(), lazy imports) without mmengine: content, errors, building."""
import sys
import textwrap
from pathlib import Path

import pytest

from registry import Config, ConfigError, Registry
from registry.errors import ConfigFileNotFoundError, ConfigKeyError, ConfigParsingError
from registry.lazy_import import LazyImport

FEATURES = Path(__file__).parent / "configs" / "new_format" / "features.py"


def write(tmp_path, name, text):
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text))
    return str(path)


def test_features_config_content_written_out_by_hand():
    cfg = Config.fromfile(str(FEATURES))
    assert cfg.to_dict() == dict(
        backbone=dict(type="ResNet", depth=50, norm_cfg=dict(type="torch.nn.BatchNorm2d", eps=1e-5),
                      out_indices=(1, 2, 3)),
        model=dict(type="Detector",
                   backbone=dict(type="ResNet", depth=18, norm_cfg=dict(type="GN", num_groups=8),
                                 out_indices=(1, 2, 3)),
                   neck=dict(type="FPN", act=dict(type="torch.nn.ReLU"), channels=[32, 64]),
                   head=dict(type="Head", num_classes=10)),
        optim_wrapper=dict(optimizer=dict(type="torch.optim.AdamW", lr=0.002, weight_decay=0.01)),
        base_seed=0,
        train_dataloader=dict(batch_size=2,
                              sampler=dict(type="mmengine.dataset.DefaultSampler", shuffle=True),
                              dataset=dict(type="Dataset", pipeline=[dict(type="Load")] * 2)),
        seed=1, stages=(1, 2, 3, 4))
    lazy = cfg.optim_wrapper.optimizer.type
    assert isinstance(lazy, LazyImport) and lazy.location.endswith("runtime.py, line 1")
    assert type(cfg.to_dict()["optim_wrapper"]["optimizer"]["type"]) is str


def test_loading_imports_nothing(tmp_path):
    path = write(tmp_path, "c.py", """
        from dort_i17_not_installed.models import Net
        import dort_i17_not_installed.layers as layers
        import dort_i17_not_installed.ops.deep
        model = dict(type=Net, act=layers.ReLU, op=dort_i17_not_installed.ops.deep.Op)
        """)
    assert Config.fromfile(path).model == dict(type="dort_i17_not_installed.models.Net",
                                               act="dort_i17_not_installed.layers.ReLU",
                                               op="dort_i17_not_installed.ops.deep.Op")
    assert "dort_i17_not_installed" not in sys.modules
    with pytest.raises(ConfigError, match=r"c.py, line 2: cannot import 'dort_i17_not_installed.models.Net'"):
        Config.fromfile(path).model.type.build()


def test_lazy_types_build_through_our_registry(tmp_path):
    path = write(tmp_path, "c.py", """
        from collections import OrderedDict
        from fractions import Fraction
        import json
        pair = dict(type=OrderedDict, a=1)
        half = dict(type=Fraction, numerator=1, denominator=2)
        dumped = json.dumps([1])  # a plain standard-library import runs
        """)
    cfg = Config.fromfile(path, lazy_import=True)  # standard-library imports alone: classic by default
    registry = Registry("thing", scope="i17_new_format")
    assert registry.build(cfg.pair) == {"a": 1} and registry.build(cfg.half) == 0.5
    assert cfg.dumped == "[1]" and "json" not in cfg
    reloaded = Config.fromstring(cfg.pretty_text, ".py")  # the dump is a classic config
    assert reloaded == cfg.to_dict() and registry.build(reloaded.pair) == {"a": 1}


def test_package_bases_and_shadowing_order(tmp_path, monkeypatch):
    write(tmp_path, "dort_i17_pkg/__init__.py", "raise RuntimeError('must not be imported')\n")
    write(tmp_path, "dort_i17_pkg/configs/base.py", "x = 1\nmodel = dict(type='A', depth=1)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    path = write(tmp_path, "cfgs/c.py", """
        from mmengine.config import read_base
        x = 5  # a base's names are bound before the file runs: the file's own value wins
        with read_base():
            from dort_i17_pkg.configs.base import *
        model.depth += 1
        """)
    assert Config.fromfile(path).to_dict() == dict(x=5, model=dict(type="A", depth=2))


@pytest.mark.parametrize("text, error, message", [
    ("_base_ = 'b.py'\nwith read_base():\n    from .b import *\n", ConfigParsingError, "cannot set _base_"),
    ("from .b import *\n", ConfigParsingError, "only allowed for base configs"),
    ("with read_base():\n    import b\n", ConfigParsingError, "only 'from <config module> import"),
    ("with read_base():\n    from .nope import *\n", ConfigFileNotFoundError, "base config .nope not found"),
    ("with read_base():\n    from .b import nope\n", ConfigKeyError, "has no name 'nope'"),
    ("with read_base():\n    from .c import *\n", ConfigError, "inheritance cycle"),
    ("from torch import nn\nx = nn.Conv2d(3, 3)\n", ConfigError, "cannot be called while the config loads"),
])
def test_errors_name_the_file(tmp_path, text, error, message):
    write(tmp_path, "b.py", "x = 1\n")
    path = write(tmp_path, "c.py", "from mmengine.config import read_base\n" + text)
    with pytest.raises(error, match=message) as caught:
        Config.fromfile(path)
    assert "c.py" in str(caught.value)


def test_lazy_import_flag_forces_a_format(tmp_path):
    path = write(tmp_path, "c.py", "import math\nfrom math import tau\nx = math.pi\n")
    assert Config.fromfile(path).to_dict() == dict(x=pytest.approx(3.14159265), tau=pytest.approx(6.2831853))
    assert Config.fromfile(path, lazy_import=True).to_dict() == dict(x=pytest.approx(3.14159265))


def test_loads_without_torch_or_mmengine_installed():
    """The registry package needs neither: both are made unimportable in a fresh interpreter."""
    import subprocess
    code = ("import sys; sys.modules['torch'] = sys.modules['mmengine'] = None\n"
            "from registry import Config, Registry\n"
            f"cfg = Config.fromfile({str(FEATURES)!r})\n"
            "assert cfg.model.neck.act.type == 'torch.nn.ReLU'\n"
            "assert Registry('r', scope='s').get('torch.nn.ReLU') is None  # not installed here\n"
            "Config.fromstring(cfg.pretty_text, '.py')\n")
    result = subprocess.run([sys.executable, "-c", code], timeout=60, capture_output=True, text=True,
                            cwd=str(Path(__file__).resolve().parents[2]))
    assert result.returncode == 0, result.stderr


def test_update_and_merge_of_base_dicts():
    cfg = Config.fromfile(str(FEATURES.with_name("update_merge.py")))
    assert cfg.optim_wrapper == dict(optimizer=dict(type="torch.optim.AdamW", lr=0.5, weight_decay=0.01),
                                     clip_grad=dict(max_norm=10))
    assert cfg.default_hooks == dict(timer=dict(interval=1))
    assert cfg.model.backbone.depth == dict(value=34) and cfg.model.backbone.type == "ResNet"
    loaded = Config(dict(a=dict(b=1, c=2)))
    loaded.a.update(dict(b=5))  # outside a new-format file, update is dict.update
    loaded.update(dict(a=dict(c=3)))
    assert loaded.a == dict(c=3)


@pytest.mark.parametrize("source, new", [
    ("_base_ = 'a.py'\nfrom torch import nn\n", False),  # _base_ makes it classic
    ("from mmengine import Config\nx = 1\n", False),  # mmengine's exception
    ("import os\nfrom collections import OrderedDict\n", False),  # standard library only
    ("from .a import x\n", True),
    ("import torch.nn as nn\n", True),
    ("from mmengine.config import read_base\nwith read_base():\n    from .a import *\n", True),
])
def test_format_detection(source, new):
    import ast

    from registry.new_format import is_new_format
    assert is_new_format(ast.parse(source)) is new
