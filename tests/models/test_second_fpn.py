"""SECONDFPN: every level resampled to one stride and concatenated."""
import pytest
import torch

from dort_plugin.models.necks import SECONDFPN


def test_brings_resnet_levels_to_stride_16(device):
    neck = SECONDFPN(in_channels=(16, 32, 64, 128), out_channels=(8, 8, 8, 8)).to(device)
    # A 64x128 image: levels at 1/4, 1/8, 1/16, 1/32.
    levels = [torch.randn(2, c, 64 // s, 128 // s).to(device) for c, s in zip((16, 32, 64, 128), (4, 8, 16, 32))]
    out = neck(levels)
    assert out.shape == (2, 32, 4, 8) and neck.out_channels == 32


def test_default_is_256_channels():
    assert SECONDFPN().out_channels == 256


def test_rejects_wrong_level_count():
    with pytest.raises(ValueError, match="levels"):
        SECONDFPN(in_channels=(4, 8), out_channels=(4, 4), upsample_strides=(1, 2))([torch.zeros(1, 4, 2, 2)])


def test_odd_coarse_level_is_cropped_to_the_common_size(device):
    # 400 px wide: 1/16 -> 25 cells, 1/32 -> 13 cells (ceil), upsampled to 26.
    neck = SECONDFPN(in_channels=(4, 8), out_channels=(2, 2), upsample_strides=(1, 2)).to(device)
    out = neck([torch.randn(1, 4, 14, 25).to(device), torch.randn(1, 8, 7, 13).to(device)])
    assert out.shape == (1, 4, 14, 25)
