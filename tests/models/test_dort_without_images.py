"""DORT trained on its detector's cached outputs loads no images, and learns exactly the same.

The geometry-only pipeline (``LoadMultiViewImages(with_images=False)``) must give the refinement
the very numbers of the image pipeline: same ``ida``, ``cam2ref``, ``ref2cur``, time offsets and
ground truth, hence the same losses; the demo switches to it once the cache is complete.
"""
import pytest
import torch
from test_dort import dort_cfg  # pytest puts this folder on sys.path
from tiny_bevdepth import tiny_cfg

import dort_plugin.datasets  # noqa: F401  (registers the dataset and transforms)
import dort_plugin.models  # noqa: F401
from dort_plugin.datasets.collate import collate
from dort_plugin.models.detectors.detector_cache import cache_covers
from dort_plugin.registry import DATASETS, MODELS


def pipeline(with_images: bool) -> list:
    """The demo's DORT training pipeline (test augmentation plus annotations)."""
    return [dict(type="LoadMultiViewImages", with_images=with_images), dict(type="LoadAnnotations3D"),
            dict(type="ImageAug3D", final_dim=(96, 176), is_train=False),
            dict(type="NormalizeMultiViewImages"), dict(type="PackDetInputs")]


def dataset(root, with_images: bool):
    return DATASETS.build(dict(type="NuScenesDataset", root=str(root), version="v1.0-trainval", split="train",
                               num_frames=2, pipeline=pipeline(with_images)))


def test_geometry_only_pipeline_gives_the_same_batch_without_images(synthetic_root):
    full, geometry = dataset(synthetic_root, True), dataset(synthetic_root, False)
    a, b = collate([full[0], full[3]]), collate([geometry[0], geometry[3]])
    assert "img" in a and "img" not in b
    assert set(a) - {"img"} == set(b)
    for key in ("intrinsics", "ida", "cam2ref", "ref2cur", "bda", "time_offsets", "frame_valid"):
        assert torch.equal(a[key], b[key]), key
    # The test resize of a 112x192 image to 96x176 is 176/192 with a bottom crop: not identity.
    assert a["ida"][0, 0, 0, 0, 0].item() == pytest.approx(176 / 192)
    for x, y in zip(a["gt_boxes"] + a["gt_labels"], b["gt_boxes"] + b["gt_labels"]):
        assert torch.equal(x, y)


def test_cached_dort_losses_are_identical_with_and_without_images(synthetic_root, tmp_path, device, to_device):
    torch.manual_seed(0)
    torch.save({"state_dict": MODELS.build(tiny_cfg(2)).state_dict()}, tmp_path / "det.pth")
    kw = dict(proposal_checkpoint=str(tmp_path / "det.pth"), cache_detector_outputs=True,
              cache_dir=str(tmp_path / "cache"))
    # Noisy ground truth joins the untrained detector's proposals, so that some are matched.
    model = MODELS.build(dort_cfg(source="both", **kw)).to(device).train()
    full, geometry = dataset(synthetic_root, True), dataset(synthetic_root, False)
    samples = range(4)  # two batches of two
    tokens = [full.infos[i]["token"] for i in samples]
    assert not cache_covers(tmp_path / "cache", tmp_path / "det.pth", tokens)
    with pytest.raises(ValueError, match="not in the detector cache"):
        model.loss(to_device(collate([geometry[0]])))  # nothing cached yet and no images to compute it

    with_images, without = [], []
    for i in samples[::2]:  # fills the cache from the image batches
        torch.manual_seed(i)
        with_images.append(model.loss(to_device(collate([full[i], full[i + 1]]))))
    assert cache_covers(tmp_path / "cache", tmp_path / "det.pth", tokens)
    model.proposal_detector.extract_feat = lambda b: pytest.fail("the detector ran despite the cache")
    for i in samples[::2]:
        torch.manual_seed(i)
        without.append(model.loss(to_device(collate([geometry[i], geometry[i + 1]]))))
    assert sum(float(x["num_matched"]) for x in with_images) > 0  # some proposals were refined
    # Bit-exact on CUDA too: every local-volume point of this batch is seen by one camera at most,
    # so the extractor's index_add (atomics on CUDA) adds a single sample to zero, in no order.
    for x, y in zip(with_images, without):
        assert set(x) == set(y)
        for key in x:
            assert torch.equal(x[key], y[key]), key


def test_demo_dort_config_drops_the_images_once_the_cache_covers_the_training_set(synthetic_root, tmp_path):
    import json

    from dort_plugin import demo
    from dort_plugin.models.detectors.detector_cache import checkpoint_fingerprint

    checkpoint = tmp_path / "detector" / "latest.pth"
    checkpoint.parent.mkdir()
    checkpoint.write_bytes(b"weights")  # only its fingerprint matters here
    det_cfg = demo.detector_config(synthetic_root, tmp_path / "detector", iters=1)

    def loads_images() -> bool:
        cfg = demo.dort_config(det_cfg, checkpoint, "pred", tmp_path / "dort", iters=1)
        (first,) = [t for t in cfg.train_dataloader.dataset.pipeline if t["type"] == "LoadMultiViewImages"]
        return first.get("with_images", True)

    assert loads_images()  # no cache yet: the detector needs the images to fill it
    cache = demo.detector_cache_dir(checkpoint)
    cache.mkdir()
    (cache / "meta.json").write_text(json.dumps(checkpoint_fingerprint(checkpoint)))
    tokens = [info["token"] for info in dataset(synthetic_root, False).infos]
    for t in tokens[:-1]:
        (cache / f"{t}.pt").write_bytes(b"")
    assert loads_images()  # one training sample is still missing
    (cache / f"{tokens[-1]}.pt").write_bytes(b"")
    assert not loads_images()
    (cache / "meta.json").write_text(json.dumps(dict(checkpoint_fingerprint(checkpoint), size=0)))
    assert loads_images()  # filled by another detector: DORT will refuse it, so load the images


def test_demo_dort_config_trains_on_extra_scenes_and_drops_the_images_once_both_are_cached(synthetic_root, tmp_path):
    import json

    from dort_plugin import demo
    from dort_plugin.datasets.synthetic import generate_synthetic_dataset
    from dort_plugin.models.detectors.detector_cache import checkpoint_fingerprint
    from dort_plugin.registry import DATASETS

    extra = generate_synthetic_dataset(tmp_path / "extra", num_scenes=2, samples_per_scene=3, seed=1,
                                       image_size=(192, 112), progress=False)
    checkpoint = tmp_path / "detector" / "latest.pth"
    checkpoint.parent.mkdir()
    checkpoint.write_bytes(b"weights")
    det_cfg = demo.detector_config(synthetic_root, tmp_path / "detector", iters=1)

    def config():
        return demo.dort_config(det_cfg, checkpoint, "pred", tmp_path / "dort", iters=1, extra_train_roots=[extra])

    def loads_images(cfg) -> list:
        return [[t.get("with_images", True) for t in part["pipeline"] if t["type"] == "LoadMultiViewImages"][0]
                for part in cfg.train_dataloader.dataset.datasets]

    cfg = config()
    assert cfg.train_dataloader.dataset.type == "ConcatDataset"
    assert [p["root"] for p in cfg.train_dataloader.dataset.datasets] == [str(synthetic_root), str(extra)]
    assert all(p["split"] == "train" for p in cfg.train_dataloader.dataset.datasets)
    both = DATASETS.build(cfg.train_dataloader.dataset)
    own, more = (DATASETS.build(dict(p, pipeline=[])) for p in cfg.train_dataloader.dataset.datasets)
    assert len(both) == len(own) + len(more) == 18 + 3  # 3 + 1 train scenes of 6 and 3 keyframes
    assert loads_images(cfg) == [True, True]
    cache = demo.detector_cache_dir(checkpoint)
    cache.mkdir()
    (cache / "meta.json").write_text(json.dumps(checkpoint_fingerprint(checkpoint)))
    for info in own.infos:
        (cache / f"{info['token']}.pt").write_bytes(b"")
    assert loads_images(config()) == [True, True]  # the extra scenes are not cached yet
    for info in more.infos:
        (cache / f"{info['token']}.pt").write_bytes(b"")
    assert loads_images(config()) == [False, False]

    # Three frames around the 2-frame detector: every part loads them, and they are cached apart
    # (the full 2-frame cache above does not count for them).
    longer = demo.dort_config(det_cfg, checkpoint, "pred", tmp_path / "dort3", iters=1,
                              extra_train_roots=[extra], num_frames=3)
    assert det_cfg.model.num_frames == 2 and longer.model.num_frames == 3
    assert longer.model.cache_dir == str(cache / "frames_3")
    assert [DATASETS.build(dict(p, pipeline=[])).num_frames for p in longer.train_dataloader.dataset.datasets] == [3, 3]
    assert longer.val_dataloader.dataset.num_frames == longer.test_dataloader.dataset.num_frames == 3
    assert loads_images(longer) == [True, True]
    assert config().model.get("num_frames") is None and config().model.cache_dir == str(cache)
