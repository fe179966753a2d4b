"""The new-format DORT configs (configs/**/*_newfmt.py) are twins of the classic ones: the same
content once each ``type`` is resolved to its class, and models built from them are identical."""
from pathlib import Path

import pytest

from registry import Config

torch = pytest.importorskip("torch")
from dort_plugin.registry import DATASETS, HOOKS, METRICS, MODELS, TASK_UTILS, TRANSFORMS  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TWINS = sorted(ROOT.glob("configs/**/*_newfmt.py"))
REGISTRIES = (MODELS, DATASETS, TRANSFORMS, HOOKS, METRICS, TASK_UTILS)


def classic_of(path: Path) -> Path:
    return path.with_name(path.name.replace("_newfmt", ""))


def resolved(value):
    """``value`` with each ``type`` string replaced by the class a registry finds for it (names
    that no registry knows, such as the runner's optimiser and scheduler names, stay strings)."""
    if isinstance(value, dict):
        out = {k: resolved(v) for k, v in value.items()}
        if isinstance(out.get("type"), str):
            found = [r.get(out["type"]) for r in REGISTRIES]
            out["type"] = next((c for c in found if c is not None), out["type"])
        return out
    if isinstance(value, (list, tuple)):
        return type(value)(resolved(v) for v in value)
    return value


def test_every_family_has_a_new_format_twin():
    names = {p.name for p in TWINS}
    assert {"dort_bevdepth_r18_synthetic_newfmt.py", "dort_pgd_r18_synthetic_newfmt.py",
            "bevdepth_r18_synthetic_newfmt.py", "pgd_r18_synthetic_newfmt.py"} <= names
    assert all("read_base" in p.read_text() and "_base_ =" not in p.read_text() for p in TWINS)


@pytest.mark.parametrize("path", TWINS, ids=lambda p: p.name)
def test_twin_has_the_classic_content(path):
    new = Config.fromfile(str(path)).to_dict()
    classic = Config.fromfile(str(classic_of(path))).to_dict()
    assert any(isinstance(v, str) and v.startswith("dort_plugin.")
               for v in _types(new))  # it does use imported classes
    assert resolved(new) == resolved(classic)


@pytest.mark.parametrize("name", ["dort/dort_bevdepth_r18_synthetic", "dort/dort_pgd_r18_synthetic"])
def test_twin_builds_the_same_model(name):
    models = []
    for suffix in ("_newfmt.py", ".py"):
        torch.manual_seed(0)
        models.append(MODELS.build(Config.fromfile(str(ROOT / "configs" / (name + suffix))).model))
    new, classic = (m.state_dict() for m in models)
    assert type(models[0]) is type(models[1]) and new.keys() == classic.keys() and len(new) > 50
    assert all(torch.equal(new[k], classic[k]) for k in new)


def _types(value):
    if isinstance(value, dict):
        if "type" in value:
            yield value["type"]
        for v in value.values():
            yield from _types(v)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from _types(v)


def test_twin_dataset_gives_the_same_samples(synthetic_root):
    """The new-format pipeline (dotted transform types) yields the classic pipeline's samples."""
    samples = []
    for name in ("synthetic_newfmt.py", "synthetic.py"):
        cfg = Config.fromfile(str(ROOT / "configs/_base_/datasets" / name)).val_dataloader.dataset
        cfg.update(root=str(synthetic_root), info_file=None)
        samples.append(DATASETS.build(cfg)[1])
    new, classic = samples
    assert new.keys() == classic.keys() and "img" in new
    for key in new:
        if isinstance(new[key], torch.Tensor):
            assert torch.equal(new[key], classic[key]), key
