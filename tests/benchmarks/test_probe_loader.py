"""The probes' val loader (``benchmarks/probe_frustum_signal.py``), which ``refinement_error.py`` reads too:
a DORT config trained on extra scenes (a ``ConcatDataset``) is probed on the detector's own val split."""
import importlib.util
from pathlib import Path

import pytest

from dort_plugin import demo
from dort_plugin.datasets.nuscenes_dataset import NuScenesDataset
from dort_plugin.evaluation.gt import load_split_infos

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def probe():
    path = ROOT / "benchmarks" / "probe_frustum_signal.py"
    spec = importlib.util.spec_from_file_location("probe_frustum_signal", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def roots(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("probe_loader")
    own = demo.ensure_dataset(tmp / "own", scenes=2, samples_per_scene=3)
    extra = demo.ensure_dataset(tmp / "extra", scenes=2, samples_per_scene=3, seed=1)
    return tmp, own, extra


@pytest.mark.parametrize("extra_scenes", [False, True])
def test_val_loader_reads_the_detectors_own_val_split(probe, roots, extra_scenes):
    tmp, own, extra = roots
    det_cfg = demo.detector_config(own, tmp / "detector", 1)
    cfg = demo.dort_config(det_cfg, tmp / "detector" / "untrained.pth", "pred", tmp / "dort", 1,
                           extra_train_roots=[extra] if extra_scenes else ())
    assert (cfg.train_dataloader.dataset.type == "ConcatDataset") == extra_scenes
    for part in demo.dataset_parts(cfg.train_dataloader.dataset):   # as a complete detector cache leaves it
        part["pipeline"][0] = dict(part["pipeline"][0], with_images=False)
    dl = probe.split_loader_config(cfg, "val")
    dataset_cfg = {k: v for k, v in dl["dataset"].items() if k != "type"}
    assert dl["dataset"]["type"] == "NuScenesDataset" and dataset_cfg["split"] == "val"
    assert Path(dataset_cfg["root"]) == Path(own)
    assert dl["sampler"] == dict(type="DefaultSampler", shuffle=False)
    # The training pipeline: the probes compare with the ground truth it loads.
    assert any(step["type"] == "LoadAnnotations3D" for step in dataset_cfg["pipeline"])
    # The val samples are not in the detector cache: their images are loaded.
    assert dataset_cfg["pipeline"][0] == dict(type="LoadMultiViewImages")
    got = [info["token"] for info in NuScenesDataset(**dataset_cfg).infos]
    want = [info["token"] for info in load_split_infos(own, "v1.0-trainval", "val")]
    train = {info["token"] for info in load_split_infos(own, "v1.0-trainval", "train")}
    assert got == want and len(got) == 3 and not train & set(got)
    # The config itself is left as it was.
    assert (cfg.train_dataloader.dataset.type == "ConcatDataset") == extra_scenes
    assert demo.dataset_parts(cfg.train_dataloader.dataset)[0]["pipeline"][0]["with_images"] is False


def test_val_loader_reads_another_roots_split(probe, roots):
    """``root``: the extra set's val split, which neither the detector nor DORT trained on
    (``refinement_error.py --root``)."""
    tmp, own, extra = roots
    det_cfg = demo.detector_config(own, tmp / "detector", 1)
    cfg = demo.dort_config(det_cfg, tmp / "detector" / "untrained.pth", "pred", tmp / "dort", 1,
                           extra_train_roots=[extra])
    dl = probe.split_loader_config(cfg, "val", root=extra)
    dataset_cfg = {k: v for k, v in dl["dataset"].items() if k != "type"}
    assert Path(dataset_cfg["root"]) == Path(extra) and dataset_cfg["split"] == "val"
    got = [info["token"] for info in NuScenesDataset(**dataset_cfg).infos]
    want = [info["token"] for info in load_split_infos(extra, "v1.0-trainval", "val")]
    own_tokens = {info["token"] for info in load_split_infos(own, "v1.0-trainval", "val")}
    assert got == want and got and not own_tokens & set(got)
    # The config's own dataset is left as it was.
    assert Path(demo.dataset_parts(cfg.train_dataloader.dataset)[0]["root"]) == Path(own)
