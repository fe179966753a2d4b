"""RecurrentRefineHead: behaviours the older tests left open (issue 22)."""
import pytest
import torch

from dort_plugin.models.refine_heads import RecurrentRefineHead
from dort_plugin.models.roi_extractors import LocalVolumeRoIExtractor
from test_local_volume import DBINS, STRIDE, box_at
from test_mutation_guards_local_volume import two_frame_scene

VX = 7  # index of vx in a (9,) box / residual


def head_with_constant_residual(residual, spatial_size=(5, 5), in_channels=3):
    """A head whose RefineNet predicts ``residual`` (9,) with log σ = 0 whatever it is shown."""
    head = RecurrentRefineHead(in_channels=in_channels, block_channels=(4,), mlp_channels=(8, 8, 8),
                               spatial_size=spatial_size)
    with torch.no_grad():
        head.net.out.bias[:9] = torch.as_tensor(residual, dtype=torch.float32)
    return head.eval()


def test_each_iteration_starts_from_the_previous_refined_boxes():
    residual = torch.tensor([0.5, -0.25, 0.1, 0.0, 0.0, 0.0, 0.05, 1.0, -0.5])
    head = head_with_constant_residual(residual)
    proposals = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]] * 2)
    given = []

    def extract(b):
        given.append(b.clone())
        return torch.rand(b.shape[0], 2, 3, 1, 5, 5)
    final, its = head(proposals, extract, torch.tensor([[0.0, 0.5]] * 2), torch.ones(2, 2, dtype=torch.bool))
    assert torch.equal(given[0], proposals)
    for k in (1, 2):
        assert torch.equal(given[k], its[k - 1]["refined"])     # all 9 attributes, velocity included
        assert torch.equal(its[k]["boxes"], its[k - 1]["refined"])
    # A constant residual adds up over the 3 iterations: vx went 1 -> 2 -> 3 -> 4.
    assert given[2][:, VX].tolist() == pytest.approx([3.0, 3.0])
    assert torch.allclose(final[:, :2], torch.tensor([[11.5, 1.25]] * 2))
    assert torch.allclose(final[:, VX:], torch.tensor([[4.0, -1.5]] * 2))
    assert torch.equal(final, its[-1]["refined"])


def test_the_refined_velocity_moves_the_next_iteration_past_volume():
    # The proposal says "at rest"; the head corrects vx by +4 m/s. The first iteration's past volume
    # has the object two cells behind; the second, warped by the refined 4 m/s, has it lined up
    # (the mechanism by which 'pred' motion improves over iterations).
    frustum, batch = two_frame_scene()
    ex = LocalVolumeRoIExtractor(xy_range=(-2.5, 2.5), z_range=(-0.5, 0.5), cell_size=1.0, motion="pred")
    residual = torch.zeros(9)
    residual[VX] = 4.0
    head = head_with_constant_residual(residual)
    volumes = []

    def extract(b):
        vol, _ = ex(b, torch.tensor([0]), frustum, batch, DBINS, STRIDE)
        volumes.append(vol)
        return vol
    with torch.no_grad():
        head(box_at(19.5, 0.0, 1.5), extract, batch["time_offsets"], torch.ones(1, 2, dtype=torch.bool),
             num_iters=2)
    first, second = volumes[0][0, 1, 1, 0], volumes[1][0, 1, 1, 0]     # past frame, channel 1, (Y, X)
    assert first[2, 0].item() == pytest.approx(1.0, abs=1e-5) and first[2, 2].item() == pytest.approx(0.0)
    assert second[2, 2].item() == pytest.approx(1.0, abs=1e-5)
