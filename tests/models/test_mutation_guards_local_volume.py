"""LocalVolumeRoIExtractor: behaviours the older tests left open (issue 22)."""
import pytest
import torch

from dort_plugin.models.roi_extractors import LocalVolumeRoIExtractor
from test_local_volume import DBINS, STRIDE, box_at, empty_frustum, make_batch, plant


def two_frame_scene():
    """A feature at (19.5, 0, 1.5) now and at (20.5, 0, 1.5) of the past frame's own reference.

    The ego moved 3 m along +x between the frames (0.5 s apart), so the past feature sits at
    (17.5, 0, 1.5) of the current reference: 2 m behind, what a 4 m/s object along +x covers.
    """
    ref2cur = torch.eye(4).expand(1, 2, 4, 4).clone()
    ref2cur[0, 1, 0, 3] = -3.0
    depth, context = empty_frustum(2)
    plant(depth, context, 0, 12, 7, 19.5)
    plant(depth, context, 1, 12, 7, 20.5)
    return dict(depth=depth, context=context), make_batch(2, ref2cur)


def past_slice(motion, box, gt_velocity=None):
    frustum, batch = two_frame_scene()
    ex = LocalVolumeRoIExtractor(xy_range=(-2.5, 2.5), z_range=(-0.5, 0.5), cell_size=1.0, motion=motion)
    vol, _ = ex(box, torch.tensor([0]), frustum, batch, DBINS, STRIDE, gt_velocity=gt_velocity)
    return vol[0, 1, 1, 0]                                    # (Y, X) of channel 1, past frame


def test_static_motion_ignores_the_box_velocity():
    # The paper's baseline: under 'static' a moving box samples the past frame at its *current*
    # place (ego motion only), so the feature shows up v * dt = 2 m (two cells) behind the centre.
    past = past_slice("static", box_at(19.5, 0.0, 1.5, vx=4.0, vy=0.0))
    assert past[2, 2].item() == pytest.approx(0.0, abs=1e-6)
    assert past[2, 0].item() == pytest.approx(1.0, abs=1e-5)
    # And the box's velocity changes nothing: the same volume as for a box at rest.
    assert torch.equal(past, past_slice("static", box_at(19.5, 0.0, 1.5)))


def test_gt_motion_uses_the_given_velocity_not_the_box_velocity():
    # The box claims to stand still, the ground truth says 4 m/s along +x: 'gt' must line up.
    past = past_slice("gt", box_at(19.5, 0.0, 1.5), gt_velocity=torch.tensor([[4.0, 0.0]]))
    assert past[2, 2].item() == pytest.approx(1.0, abs=1e-5)
    # A NaN ground-truth velocity (instance annotated once) counts as zero, as 'static'.
    nan_past = past_slice("gt", box_at(19.5, 0.0, 1.5, vx=4.0), gt_velocity=torch.tensor([[float("nan")] * 2]))
    assert nan_past[2, 0].item() == pytest.approx(1.0, abs=1e-5)


def test_gt_motion_without_a_velocity_is_a_clear_error():
    with pytest.raises(ValueError, match="needs gt_velocity"):
        past_slice("gt", box_at(19.5, 0.0, 1.5))
    with pytest.raises(ValueError, match="motion must be one of"):
        LocalVolumeRoIExtractor(motion="ego")
