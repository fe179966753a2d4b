"""CenterPoint head: Gaussian targets, encode/decode round trip, circle NMS, losses."""
import math

import torch

from dort_plugin.models.coders import CenterPointBBoxCoder
from dort_plugin.models.dense_heads import CenterPointHead
from dort_plugin.models.task_utils import draw_gaussian, gaussian_radius
from dort_plugin.structures.nms import circle_nms

CODER = dict(type="CenterPointBBoxCoder", pc_range=(-8.0, -8.0), voxel_size=(0.5, 0.5), out_size_factor=2,
             post_center_range=(-10.0, -10.0, -5.0, 10.0, 10.0, 5.0), score_threshold=0.5)
GT = torch.tensor([
    [1.3, -2.7, 0.8, 4.2, 1.9, 1.6, 0.4, 3.0, -1.0],
    [-6.1, 5.2, -0.3, 0.6, 0.7, 1.8, -2.9, 0.2, 0.5],
    [7.4, 7.9, 1.1, 10.0, 2.5, 3.2, 3.0, 0.0, 0.0],
])
LABELS = torch.tensor([0, 8, 3])


def make_head(**kw):
    return CenterPointHead(in_channels=6, num_classes=10, shared_channels=8, head_channels=8, bbox_coder=CODER, **kw)


def test_gaussian_radius_hand_value():
    # 4 x 2 box, overlap 0.5: roots 2.0 (inward), 1.5 (outward-style), 1.0 (mixed) -> smallest root.
    lw, s, o = 8.0, 6.0, 0.5
    r1 = (s + math.sqrt(s * s - 4 * lw * (1 - o) / (1 + o))) / 2
    r2 = (2 * s + math.sqrt(4 * s * s - 16 * (1 - o) * lw)) / 2
    r3 = (-2 * o * s + math.sqrt(4 * o * o * s * s - 16 * o * (o - 1) * lw)) / 2
    assert math.isclose(gaussian_radius(4.0, 2.0, 0.5), min(r1, r2, r3))


def test_draw_gaussian_peak_and_clipping(device):
    hm = torch.zeros(5, 6, device=device)
    draw_gaussian(hm, (0, 2), radius=2)
    sigma = 5 / 6
    assert hm[2, 0] == 1.0
    assert math.isclose(hm[2, 1].item(), math.exp(-1 / (2 * sigma ** 2)), rel_tol=1e-6)
    assert math.isclose(hm[0, 2].item(), math.exp(-8 / (2 * sigma ** 2)), rel_tol=1e-6)
    assert hm[:, 3:].sum() == 0  # radius 2 reaches column 2 only


def test_encode_decode_cells_round_trip(device):
    coder = CenterPointBBoxCoder(pc_range=(-8.0, -8.0), voxel_size=(0.5, 0.5), out_size_factor=2)
    cells, inside, codes, extent = coder.encode(GT.to(device), (16, 16))
    assert inside.all() and cells[0].tolist() == [9, 5]  # (1.3 + 8) / 1 = 9.3, (-2.7 + 8) = 5.3
    assert torch.allclose(extent[0].cpu(), torch.tensor([4.2, 1.9]))
    assert torch.allclose(coder.decode_cells(cells, codes).cpu(), GT, atol=1e-5)


def test_head_targets_decode_to_the_ground_truth(device):
    """Decoding the head's own targets (as perfect maps) reproduces the GT boxes."""
    head = make_head(max_pool_kernel=3, nms_radius=[1.0] * 10).to(device).eval()
    t = head.get_targets([GT.to(device)], [LABELS.to(device)], (16, 16))
    assert t["heatmap"].eq(1).sum() == 3 and t["mask"].all()
    logit = torch.logit(t["heatmap"].clamp(1e-4, 1 - 1e-4))
    codes = torch.zeros(1, 10, 16 * 16, device=device)
    codes[0, :, t["index"][0]] = t["codes"][0].T
    codes = codes.view(1, 10, 16, 16)
    preds = dict(heatmap=logit, reg=codes[:, 0:2], height=codes[:, 2:3], dim=codes[:, 3:6],
                 rot=codes[:, 6:8], vel=codes[:, 8:10])
    out = {k: v.cpu() for k, v in head.predict(preds)[0].items()}
    order = out["boxes"][:, 0].argsort()
    gt_order = GT[:, 0].argsort()
    assert torch.allclose(out["boxes"][order], GT[gt_order], atol=1e-4)
    assert out["labels"][order].tolist() == LABELS[gt_order].tolist()


def test_off_map_boxes_are_masked(device):
    head = make_head().to(device)
    far = torch.tensor([[30.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]], device=device)
    t = head.get_targets([far, torch.zeros(0, 9, device=device)],
                         [torch.tensor([0], device=device), torch.zeros(0, dtype=torch.long, device=device)], (16, 16))
    assert not t["mask"].any() and t["heatmap"].sum() == 0


def test_circle_nms_hand_case(device):
    centers = torch.tensor([[0.0, 0.0], [0.5, 0.0], [3.0, 0.0], [0.2, 0.1], [3.4, 0.0]], device=device)
    scores = torch.tensor([0.9, 0.8, 0.7, 0.95, 0.6], device=device)
    labels = torch.tensor([0, 0, 0, 1, 0], device=device)
    keep = circle_nms(centers, scores, torch.tensor(1.0, device=device), labels)
    # 3 (label 1) suppresses nothing of label 0; 0 suppresses 1; 2 suppresses 4.
    assert keep.tolist() == [3, 0, 2]
    assert circle_nms(centers, scores, torch.tensor(1.0, device=device)).tolist() == [3, 2]


def test_loss_prefers_the_right_maps(device):
    head = make_head().to(device)
    gt, labels = GT.to(device), LABELS.to(device)
    t = head.get_targets([gt], [labels], (16, 16))
    codes = torch.zeros(1, 10, 256, device=device)
    codes[0, :, t["index"][0]] = t["codes"][0].T
    codes = codes.view(1, 10, 16, 16)
    good = dict(heatmap=torch.logit(t["heatmap"].clamp(1e-4, 1 - 1e-4)), reg=codes[:, 0:2],
                height=codes[:, 2:3], dim=codes[:, 3:6], rot=codes[:, 6:8], vel=codes[:, 8:10])
    bad = {k: torch.zeros_like(v) for k, v in good.items()}
    lg, lb = head.loss(good, [gt], [labels]), head.loss(bad, [gt], [labels])
    assert lg["loss_bbox"].item() < 1e-5 < lb["loss_bbox"].item()
    assert lg["loss_heatmap"] < lb["loss_heatmap"]
    # L1 of the zero maps by hand: weights 1 (8 channels) and 0.2 (velocity), mean over 3 boxes, x 0.25.
    w = torch.tensor([1.0] * 8 + [0.2, 0.2], device=device)
    expected = 0.25 * (t["codes"][0].abs() * w).sum() / 3
    assert torch.allclose(lb["loss_bbox"], expected, rtol=1e-4)


def test_forward_shapes(device):
    out = make_head().to(device)(torch.randn(2, 6, 16, 16).to(device))
    shapes = {k: tuple(v.shape[1:2]) for k, v in out.items()}
    assert shapes == dict(heatmap=(10,), reg=(2,), height=(1,), dim=(3,), rot=(2,), vel=(2,))
