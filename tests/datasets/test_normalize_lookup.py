"""``NormalizeMultiViewImages``' table lookup gives the formula's values bit for bit."""
import numpy as np
import pytest
import torch

from dort_plugin.datasets.transforms import NormalizeMultiViewImages, PackDetInputs


@pytest.mark.parametrize("to_rgb", [True, False])
def test_lookup_is_bit_identical_to_the_formula(to_rgb):
    norm = NormalizeMultiViewImages(mean=(100.5, 110.0, 120.25), std=(50.0, 61.5, 7.0), to_rgb=to_rgb)
    img = np.random.default_rng(0).integers(0, 256, (2, 3, 8, 10, 3), dtype=np.uint8)
    img[0, 0, 0, :3] = [[0, 0, 0], [255, 255, 255], [1, 128, 254]]  # the ends of the table
    out = norm({"img": img})["img"]
    x = img.astype(np.float32)
    expected = ((x[..., ::-1] if to_rgb else x) - norm.mean) / norm.std
    assert out.shape == img.shape and out.dtype == np.float32
    assert np.array_equal(out.view(np.uint32), expected.view(np.uint32))
    # hand-computed: the first pixel is black, its first output channel is (0 - mean) / std
    first = 2 if to_rgb else 0
    assert out[0, 0, 0, 0, 0] == np.float32((np.float32(0) - np.float32(norm.mean[0])) / np.float32(norm.std[0]))
    assert out[0, 0, 0, 2, 0] == np.float32((np.float32(img[0, 0, 0, 2, first]) - norm.mean[0]) / norm.std[0])


def test_packed_image_is_the_channels_first_formula():
    img = np.random.default_rng(1).integers(0, 256, (1, 2, 4, 6, 3), dtype=np.uint8)
    results = NormalizeMultiViewImages()({"img": img})
    results.update(frames=[{"token": "t", "timestamp": 0, "ego2global": np.eye(4)}], frame_valid=[True],
                   intrinsics=np.zeros((1, 2, 3, 3)), ida=np.zeros((1, 2, 3, 3)), cam2ref=np.zeros((1, 2, 4, 4)),
                   ref2cur=np.zeros((1, 4, 4)), bda=np.eye(4), time_offsets=np.zeros(1))
    packed = PackDetInputs()(results)["img"]
    x = img.astype(np.float32)[..., ::-1]
    expected = torch.from_numpy(np.ascontiguousarray(((x - results["img_norm"]["mean"]) / results["img_norm"]["std"])
                                                     .astype(np.float32).transpose(0, 1, 4, 2, 3)))
    assert packed.is_contiguous() and torch.equal(packed, expected)


def test_float_images_still_use_the_formula():
    img = np.random.default_rng(2).uniform(0, 255, (1, 1, 3, 4, 3)).astype(np.float32)
    norm = NormalizeMultiViewImages()
    assert np.array_equal(norm({"img": img})["img"], (img[..., ::-1] - norm.mean) / norm.std)


def test_in_model_keeps_uint8_and_packs_it_channels_first():
    img = np.random.default_rng(3).integers(0, 256, (1, 2, 4, 6, 3), dtype=np.uint8)
    results = NormalizeMultiViewImages(in_model=True)({"img": img})
    assert results["img"] is img
    results.update(frames=[{"token": "t", "timestamp": 0, "ego2global": np.eye(4)}], frame_valid=[True],
                   intrinsics=np.zeros((1, 2, 3, 3)), ida=np.zeros((1, 2, 3, 3)), cam2ref=np.zeros((1, 2, 4, 4)),
                   ref2cur=np.zeros((1, 4, 4)), bda=np.eye(4), time_offsets=np.zeros(1))
    sample = PackDetInputs()(results)
    assert sample["img"].dtype == torch.uint8 and sample["img"].is_contiguous()
    assert torch.equal(sample["img"], torch.from_numpy(img.transpose(0, 1, 4, 2, 3).copy()))
    assert sample["metas"]["img_norm"] == dict(mean=NormalizeMultiViewImages().mean.tolist(),
                                               std=NormalizeMultiViewImages().std.tolist(), to_rgb=True)
