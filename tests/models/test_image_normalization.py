"""Images normalised in the model (``NormalizeMultiViewImages(in_model=True)``) equal the loader's."""
import numpy as np
import pytest
import torch
from tiny_bevdepth import tiny_batch, tiny_cfg  # pytest puts this folder on sys.path

import dort_plugin.models  # noqa: F401  (registers the components)
from dort_plugin.datasets.transforms import NormalizeMultiViewImages
from dort_plugin.models.detectors.pgd import image_features
from dort_plugin.models.image_normalization import normalized_images
from dort_plugin.registry import MODELS

MEAN, STD = (100.5, 110.0, 120.25), (50.0, 61.5, 7.0)


def loader_and_model_inputs(img_hwc: np.ndarray, to_rgb: bool):
    """(T, N, H, W, 3) uint8 -> the loader-normalised float batch image and the uint8 one with its
    metas, both (1, T, N, 3, H, W)."""
    in_loader = NormalizeMultiViewImages(MEAN, STD, to_rgb)({"img": img_hwc})
    in_model = NormalizeMultiViewImages(MEAN, STD, to_rgb, in_model=True)({"img": img_hwc})
    assert in_model["img"] is img_hwc and in_model["img_norm"] == in_loader["img_norm"]
    chw = (0, 1, 4, 2, 3)
    floats = torch.from_numpy(np.ascontiguousarray(in_loader["img"].transpose(chw)))[None]
    uint8 = torch.from_numpy(np.ascontiguousarray(img_hwc.transpose(chw)))[None]
    return floats, uint8, [dict(sample_token="s", img_norm=in_model["img_norm"])]


@pytest.mark.parametrize("to_rgb", [True, False])
def test_uint8_images_normalised_in_the_model_equal_the_loaders_to_the_bit(to_rgb, device):
    img = np.random.default_rng(0).integers(0, 256, (2, 3, 8, 10, 3), dtype=np.uint8)
    img[0, 0, 0, :2] = [[0, 0, 0], [255, 255, 255]]
    floats, uint8, metas = loader_and_model_inputs(img, to_rgb)
    out = normalized_images(uint8.to(device), metas, "test")
    assert out.dtype == torch.float32 and out.device.type == torch.device(device).type
    assert torch.equal(out.cpu().view(torch.int32), floats.view(torch.int32))
    # hand-computed: the black pixel's first output channel is (0 - mean[0]) / std[0]
    assert out[0, 0, 0, 0, 0, 0].item() == np.float32(np.float32(-MEAN[0]) / np.float32(STD[0]))
    # the white pixel, RGB or not, reads 255 in every channel
    assert out[0, 0, 0, 2, 0, 1].item() == np.float32((np.float32(255) - np.float32(MEAN[2])) / np.float32(STD[2]))


def test_float_images_pass_through_and_bad_metas_are_named():
    floats = torch.zeros(1, 1, 1, 3, 2, 2)
    assert normalized_images(floats, [], "test") is floats
    uint8 = torch.zeros(2, 1, 1, 3, 2, 2, dtype=torch.uint8)
    norm = dict(mean=[0.0] * 3, std=[1.0] * 3, to_rgb=True)
    with pytest.raises(ValueError, match="PGD.*sample 'b'.*img_norm.*NormalizeMultiViewImages"):
        normalized_images(uint8, [dict(sample_token="a", img_norm=norm), dict(sample_token="b")], "PGD")
    with pytest.raises(ValueError, match="different img_norm"):
        normalized_images(uint8, [dict(img_norm=norm), dict(img_norm=dict(norm, to_rgb=False))], "PGD")


def test_bevdepth_learns_the_same_from_uint8_images(device, to_device):
    img = np.random.default_rng(1).integers(0, 256, (2, 2, 32, 64, 3), dtype=np.uint8)
    floats, uint8, metas = loader_and_model_inputs(img, True)
    losses = []
    for image in (floats, uint8):
        torch.manual_seed(0)
        model = MODELS.build(tiny_cfg(2)).to(device)
        batch = dict(tiny_batch(2), img=image, metas=metas)
        losses.append({k: v.item() for k, v in model.loss(to_device(batch)).items()})
    assert losses[0] == losses[1]


def test_pgd_image_features_are_the_same_from_uint8_images(device, to_device):
    img = np.random.default_rng(2).integers(0, 256, (1, 2, 32, 64, 3), dtype=np.uint8)
    floats, uint8, metas = loader_and_model_inputs(img, True)
    torch.manual_seed(0)
    backbone = MODELS.build(dict(type="ResNet", depth=18, base_channels=8, out_indices=(3,))).to(device)
    feats = [image_features(backbone, None, to_device(dict(img=image, metas=metas)), (32,), "PGD")[0]
             for image in (floats, uint8)]
    assert feats[0].shape == (1, 1, 2, 64, 1, 2) and torch.equal(feats[0], feats[1])
