"""The ``dort config print`` and ``dort registry list`` commands."""
import json
import shutil
import subprocess
import textwrap
from pathlib import Path

import pytest
import yaml

from dort_plugin.cli import main
from registry import Config

ROOT = Path(__file__).resolve().parents[1]
SCHEDULE = ROOT / "configs/_base_/schedules/adamw_24e.py"


@pytest.fixture
def child_cfg(tmp_path):
    shutil.copytree(ROOT / "configs/_base_", tmp_path / "_base_")
    path = tmp_path / "run.py"
    path.write_text(textwrap.dedent("""
        _base_ = ['./_base_/default_runtime.py', './_base_/schedules/adamw_24e.py']
        model = dict(type='Toy', backbone=dict(depth=50), names=['a', 'b'])
        """))
    return path


def test_config_print_shows_the_merged_config_with_options(child_cfg, capsys):
    rc = main(["config", "print", str(child_cfg), "--cfg-options", "model.backbone.depth=18",
               "model.names.1=c d", "work_dir='out dir'", "train_cfg.max_epochs=2"])
    out = capsys.readouterr().out
    assert rc == 0
    printed = Config.fromstring(out, ".py")
    assert printed.model == dict(type="Toy", backbone=dict(depth=18), names=["a", "c d"])
    assert printed.work_dir == "out dir"
    assert printed.train_cfg == dict(max_epochs=2, val_interval=24)
    assert printed.optim_wrapper.optimizer == dict(type="AdamW", lr=2e-4, weight_decay=1e-2)
    assert printed.default_scope == "dort_plugin"


def test_config_print_formats(child_cfg, capsys):
    assert main(["config", "print", str(SCHEDULE), "--format", "yaml"]) == 0
    data = yaml.safe_load(capsys.readouterr().out)
    assert data["param_scheduler"] == [dict(type="MultiStepLR", by_epoch=True, milestones=[18, 22], gamma=0.1)]
    assert main(["config", "print", str(SCHEDULE), "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)["optim_wrapper"]["clip_grad"] == dict(max_norm=35, norm_type=2)


def test_config_print_errors(tmp_path, capsys):
    assert main(["config", "print", str(tmp_path / "missing.py")]) == 1
    assert "dort config print: error: config file not found:" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["config", "print", str(SCHEDULE), "--cfg-options", "lr=[1"])
    assert "--cfg-options 'lr=[1': unclosed '['" in capsys.readouterr().err
    assert main(["config", "print", str(SCHEDULE), "--cfg-options", "param_scheduler.3.gamma=1"]) == 1
    assert "param_scheduler.3: index 3 is out of range" in capsys.readouterr().err


def test_registry_list(capsys):
    from dort_plugin.registry import DATASETS, MODELS
    assert main(["registry", "list", "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    assert list(listing)[:2] == ["model", "dataset"]
    assert set(listing["model"]) == set(MODELS) and len(listing["model"]) > 0
    for name, where in listing["model"].items():
        obj = MODELS.get(name)
        assert where == f"{obj.__module__}.{obj.__qualname__}"
    assert listing["model"]["ResNet"].startswith("dort_plugin.models.")
    assert main(["registry", "list", "dataset"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"dataset ({len(DATASETS)}, scope dort_plugin):")
    assert "model (" not in out
    assert main(["registry", "list", "nope"]) == 1
    assert "unknown registry 'nope'; known: model, dataset" in capsys.readouterr().err


def test_console_script_runs():
    dort = shutil.which("dort")
    if dort is None:
        pytest.skip("the dort console script is not installed (pip install -e .)")
    result = subprocess.run([dort, "config", "print", str(SCHEDULE)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    expected = "param_scheduler = [dict(type='MultiStepLR', by_epoch=True, milestones=[18, 22], gamma=0.1)]"
    assert expected in result.stdout
