"""dort_plugin.mmengine: mmengine's own Registry.build makes DORT models and datasets."""
from pathlib import Path

import pytest

from registry import Config

mmengine = pytest.importorskip("mmengine")
torch = pytest.importorskip("torch")
from mmengine.registry import DATASETS, HOOKS, METRICS, MODELS, TASK_UTILS, TRANSFORMS  # noqa: E402

from dort_plugin import registry as ours  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bridge():
    import dort_plugin.mmengine as bridge
    return bridge


def test_every_component_is_in_a_dort_child_of_mmengines_roots(bridge):
    for name, root in dict(MODELS=MODELS, DATASETS=DATASETS, TRANSFORMS=TRANSFORMS, HOOKS=HOOKS,
                           METRICS=METRICS, TASK_UTILS=TASK_UTILS).items():
        child = getattr(bridge, name)
        assert child.parent is root and child.scope == "dort" and root._children["dort"] is child
        names = getattr(ours, name).module_dict
        assert names and all(root.get(f"dort.{key}") is cls for key, cls in names.items())
    import importlib
    assert importlib.reload(bridge).MODELS is bridge.MODELS  # importing twice is harmless


@pytest.mark.parametrize("config", ["dort/dort_bevdepth_r18_synthetic.py", "dort/dort_pgd_r18_synthetic_newfmt.py"])
def test_mmengine_builds_a_dort_model_equal_to_ours(bridge, config):
    model_cfg = Config.fromfile(str(ROOT / "configs" / config)).model.to_dict()
    model_cfg["type"] = "dort.DORT"  # what an mmengine project writes
    torch.manual_seed(0)
    theirs = MODELS.build(model_cfg)
    torch.manual_seed(0)
    mine = ours.MODELS.build(Config.fromfile(str(ROOT / "configs" / config)).model)
    assert type(theirs).__name__ == "DORT" and type(theirs) is type(mine)
    a, b = theirs.state_dict(), mine.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_mmengine_builds_a_dataset_with_its_pipeline(bridge, synthetic_root):
    cfg = Config.fromfile(str(ROOT / "configs/_base_/datasets/synthetic.py"))
    dataset_cfg = cfg.val_dataloader.dataset.to_dict()
    dataset_cfg.update(type="dort.NuScenesDataset", root=str(synthetic_root), info_file=None)
    dataset = DATASETS.build(dataset_cfg)
    reference = ours.DATASETS.build(dict(dataset_cfg, type="NuScenesDataset"))
    assert type(dataset) is type(reference) and len(dataset) == len(reference) > 0
    sample, expected = dataset[0], reference[0]
    assert sample.keys() == expected.keys()
    assert torch.equal(sample["img"], expected["img"])


def test_default_scope_and_custom_imports_route_to_the_bridge(tmp_path):
    path = tmp_path / "mm.py"
    path.write_text("custom_imports = dict(imports=['dort_plugin.mmengine'])\n"
                    "default_scope = 'dort'\n"
                    "coder = dict(type='BoxResidualCoder')\n")
    cfg = mmengine.Config.fromfile(str(path))  # imports the bridge, as an mmengine project would
    from mmengine.registry import DefaultScope
    with DefaultScope.overwrite_default_scope("dort"):
        coder = TASK_UTILS.build(cfg.coder)
    assert coder is not None and type(coder) is ours.TASK_UTILS.get("BoxResidualCoder")
