"""PGD-style head and its coder: geometry by hand, encode/decode round trips, oracle decoding."""
import math

import pytest
import torch

import dort_plugin.models  # noqa: F401  (registers the head, coder and losses)
from dort_plugin.models.base_detector import undo_bda
from dort_plugin.registry import MODELS, TASK_UTILS
from dort_plugin.structures.boxes import transform_boxes
from dort_plugin.structures.nms import nms_bev

IMG_H, IMG_W = 96, 160  # network input; stride 16 -> 6 x 10 cells
FLIP = torch.tensor([[-1.0, 0, IMG_W], [0, 1, 0], [0, 0, 1]])  # horizontal image flip (an ida)


def camera_rig(num_cams=6):
    """A nuScenes-like ring of cameras: intrinsics K, ida (each (N, 3, 3)) and cam2ref (N, 4, 4).

    The original 200 x 120 image (f = 100 px) is resized by 0.8 and shifted by (-4, -2) px, so
    the network sees f = 80 px and the principal point at (76, 46).
    """
    K = torch.tensor([[100.0, 0, 100], [0, 100.0, 60], [0, 0, 1]])
    ida = torch.tensor([[0.8, 0, -4], [0, 0.8, -2], [0, 0, 1]])
    cam2ref = []
    for n in range(num_cams):
        yaw = 2 * math.pi * n / num_cams
        c, s = math.cos(yaw), math.sin(yaw)
        t = torch.eye(4)
        # Columns: camera x (right), y (down), z (forward) in the reference frame.
        t[:3, :3] = torch.tensor([[s, 0, c], [-c, 0, s], [0, -1.0, 0]])
        t[:3, 3] = torch.tensor([1.0 * c, 1.0 * s, 1.5])
        cam2ref.append(t)
    return K.expand(num_cams, 3, 3), ida.expand(num_cams, 3, 3), torch.stack(cam2ref)


def rig(device="cpu"):
    """Network intrinsics ``ida @ K`` (6, 3, 3) and cam2ref (6, 4, 4) of ``camera_rig``, on ``device``."""
    K, ida, cam2ref = camera_rig()
    return (ida @ K).to(device), cam2ref.to(device)


def scene_boxes(device="cpu"):
    """Five separated boxes around the ego (reference frame), some moving, one with NaN velocity."""
    return torch.tensor([
        [12.0, 0.5, 0.8, 4.2, 1.9, 1.6, 0.3, 5.0, 0.5],
        [-15.0, 3.0, 1.0, 10.0, 2.8, 3.2, 2.9, 0.0, 0.0],
        [4.0, 9.0, 0.9, 0.7, 0.7, 1.8, -1.2, 1.0, -0.8],
        [-6.0, -8.0, 0.5, 0.5, 0.5, 0.9, -2.8, 0.0, float("nan")],
        [20.0, -14.0, 1.2, 2.2, 0.8, 1.5, 1.9, -3.0, 2.0],
    ], device=device)


def make_head(**kwargs):
    cfg = dict(type="PGDHead", num_classes=10, in_channels=32, feat_channels=32, norm_groups=8,
               bbox_coder=dict(type="PGDBBoxCoder", depth_bins=(1.0, 41.0, 1.0)),
               test_cfg=dict(nms_pre=60, score_thr=0.3, nms_thr=0.1, max_num=50))
    cfg.update(kwargs)
    return MODELS.build(cfg)


def test_coder_round_trip_random_boxes(device):
    torch.manual_seed(0)
    coder = TASK_UTILS.build(dict(type="PGDBBoxCoder"))
    cam_k, cam2ref = rig()
    P = 200
    cam = torch.randint(0, 6, (P,))
    # Centres in front of each camera: camera-frame points mapped to the reference frame.
    p_cam = torch.stack([torch.empty(P).uniform_(-8, 8), torch.empty(P).uniform_(-1, 2),
                         torch.empty(P).uniform_(2, 50)], dim=1)
    centre = (cam2ref[cam, :3, :3] @ p_cam[..., None])[..., 0] + cam2ref[cam, :3, 3]
    boxes = torch.cat([centre, torch.empty(P, 3).uniform_(0.3, 12), torch.empty(P, 1).uniform_(-math.pi, math.pi),
                       torch.randn(P, 2) * 5], dim=1)
    points = torch.rand(P, 2) * torch.tensor([IMG_W, IMG_H])
    strides = torch.full((P,), 16.0)
    # Every other location sees a horizontally flipped image (u -> W - u).
    k = torch.where((torch.arange(P) % 2 == 0)[:, None, None], FLIP @ cam_k[cam], cam_k[cam])
    # Drawn on the CPU (the same boxes on every device), coded on ``device``, compared on the CPU.
    on = [x.to(device) for x in (boxes, points, strides, k, cam2ref[cam])]
    t = coder.encode(*on)
    assert t["depth"].cpu() == pytest.approx(p_cam[:, 2], abs=1e-4)
    out = coder.decode(t["offset"], t["depth"], t["log_size"], t["yaw"], t["dir"], t["velo"], *on[1:]).cpu()
    assert torch.allclose(out[:, :6], boxes[:, :6], atol=1e-3)
    yaw_err = torch.remainder(out[:, 6] - boxes[:, 6] + math.pi, 2 * math.pi) - math.pi
    assert yaw_err.abs().max() < 1e-4
    assert torch.allclose(out[:, 7:], boxes[:, 7:], atol=1e-4)


def test_coder_hand_computed_front_camera(device):
    """A box on the front camera's optical axis 10 m ahead projects to the principal point."""
    coder = TASK_UTILS.build(dict(type="PGDBBoxCoder", dir_offset=math.pi / 4))
    cam_k, cam2ref = rig(device)
    box = torch.tensor([[11.0, 0.0, 1.5, 4.0, 2.0, 1.5, math.pi / 2, 3.0, 0.0]], device=device)
    t = coder.encode(box, torch.tensor([[68.0, 40.0]], device=device), torch.tensor([16.0], device=device),
                     cam_k[:1], cam2ref[:1])
    # Principal point (76, 46); location (68, 40); stride 16.
    assert t["offset"][0].tolist() == pytest.approx([0.5, 0.375])
    assert t["depth"].item() == pytest.approx(10.0)
    assert t["yaw"].item() == pytest.approx(math.pi / 2)                  # azimuth 0
    assert t["dir"].item() == 0                                             # pi/2 - pi/4 in [0, pi)
    assert t["velo"][0].tolist() == pytest.approx([3.0, 0.0])
    assert t["log_size"][0].tolist() == pytest.approx([math.log(4), math.log(2), math.log(1.5)])
    # Seen from the left camera (yaw 60 deg), azimuth is measured from that camera's centre.
    box_left = torch.tensor([[0.5, 10.0 * math.sqrt(3) / 2 + 0.866, 1.5, 4.0, 2.0, 1.5, 0.0, 0.0, 2.0]],
                            device=device)
    t = coder.encode(box_left, torch.zeros(1, 2, device=device), torch.ones(1, device=device), cam_k[1:2],
                     cam2ref[1:2])
    az = math.atan2(box_left[0, 1].item() - 0.866, box_left[0, 0].item() - 0.5)
    assert t["yaw"].item() == pytest.approx(-az, abs=1e-5)
    assert t["velo"][0].tolist() == pytest.approx([2.0 * math.sin(az), 2.0 * math.cos(az)], abs=1e-5)


def test_flipped_image_targets_equal_those_of_the_mirrored_scene(device):
    """What a flipped front camera sees of a box is what the unflipped camera sees of the box
    mirrored about the camera's vertical plane (y -> -y here): same angle, velocity and depth."""
    coder = TASK_UTILS.build(dict(type="PGDBBoxCoder"))
    cam_k, cam2ref = rig(device)
    box = torch.tensor([[15.0, 3.0, 1.0, 4.0, 2.0, 1.5, 0.7, 4.0, 1.5]], device=device)
    mirrored = box * torch.tensor([1.0, -1, 1, 1, 1, 1, -1, 1, -1], device=device)
    pt, st = torch.tensor([[50.0, 40.0]], device=device), torch.tensor([16.0], device=device)
    a = coder.encode(box, pt, st, FLIP.to(device) @ cam_k[:1], cam2ref[:1])
    b = coder.encode(mirrored, pt, st, cam_k[:1], cam2ref[:1])
    for key in ["yaw", "velo", "depth", "log_size"]:
        assert torch.allclose(a[key], b[key], atol=1e-5), key
    assert torch.equal(a["dir"], b["dir"])
    # The flip moves the projected centre to u' = W - u.
    plain = coder.encode(box, pt, st, cam_k[:1], cam2ref[:1])
    u_plain = pt[0, 0] + 16 * plain["offset"][0, 0]
    assert (pt[0, 0] + 16 * a["offset"][0, 0]).item() == pytest.approx(IMG_W - u_plain.item(), abs=1e-3)


def test_prob_depth_and_direction_bins(device):
    coder = TASK_UTILS.build(dict(type="PGDBBoxCoder", depth_bins=(2.0, 12.0, 2.0)))
    assert coder.num_depth_bins == 5
    assert coder.bin_depths(torch.zeros(1, device=device)).tolist() == pytest.approx([3, 5, 7, 9, 11])
    logits = torch.full((2, 5), -1e4, device=device)
    logits[0, 2] = 0.0
    logits[1, 0] = logits[1, 1] = 0.0
    assert coder.prob_depth(logits).tolist() == pytest.approx([7.0, 4.0])
    alpha = torch.linspace(-math.pi, math.pi - 1e-3, 50, device=device)
    dirs = coder.dir_target(alpha)
    assert set(dirs.tolist()) == {0, 1}
    back = coder.decode_yaw(alpha + math.pi * (torch.arange(50, device=device) % 2), dirs)   # regression is mod pi
    err = torch.remainder(back - alpha + math.pi, 2 * math.pi) - math.pi
    assert err.abs().max() < 1e-5
    with pytest.raises(ValueError, match="depth_bins"):
        TASK_UTILS.build(dict(type="PGDBBoxCoder", depth_bins=(10.0, 5.0, 1.0)))


def _feats(batch=1, cams=6, channels=32, device="cpu"):
    """Random feature maps, drawn on the CPU (the same on every device) and moved to ``device``."""
    return [torch.randn(batch * cams, channels, IMG_H // 16, IMG_W // 16).to(device)]


def _targets(head, boxes, cam_k, cam2ref):
    feats = _feats(device=boxes.device)
    points, strides, ranges = head.points(feats)
    labels = torch.arange(len(boxes), device=boxes.device) % 10
    out = head.get_targets(points, strides, ranges, [boxes], [labels], cam_k[None], cam2ref[None], (IMG_H, IMG_W))
    return points, strides, labels, out


def test_points_follow_the_cell_centre_convention(device):
    head = make_head().to(device)
    points, strides, ranges = head.points(_feats(device=device))
    assert points.shape == (60, 2)
    assert points[0].tolist() == [8.0, 8.0] and points[11].tolist() == [24.0, 24.0]
    assert strides.unique().tolist() == [16.0]


def test_assignment_hand_computed(device):
    """A 4 m cube straight ahead of the front camera at 10 m: its centre projects to (76, 46)."""
    head = make_head().to(device)
    cam_k, cam2ref = rig(device)
    box = torch.tensor([[11.0, 0.0, 1.5, 4.0, 4.0, 4.0, 0.0, 0.0, 0.0]], device=device)
    points, strides, _, (labels, assigned, centerness) = _targets(head, box, cam_k, cam2ref)
    pos = (labels[0, 0] < 10).nonzero()[:, 0]
    # Front face at 8 m, +-2 m: the 2D extent is 76 +- 20 by 46 +- 20 px; cell centres are at
    # 8 + 16 k, so u in {72, 88} and v in {40, 56}, all within 1.5 * 16 px of the centre.
    assert sorted(map(tuple, points[pos].tolist())) == [(72, 40), (72, 56), (88, 40), (88, 56)]
    dist = ((points[pos] - torch.tensor([76.0, 46.0], device=device)) ** 2).sum(1).sqrt()
    assert centerness[0, 0, pos].cpu() == pytest.approx(torch.exp(-2.5 * dist / (math.sqrt(2) * 24)).cpu())
    assert (labels[0, 3] == 10).all()  # the back camera does not see it
    assert torch.equal(assigned[0, 0, pos], box.expand(len(pos), 9))


def test_head_targets_decode_to_ground_truth(device):
    """The head's own regression targets decode back to the assigned GT boxes, in every camera."""
    head = make_head().to(device)
    cam_k, cam2ref = rig(device)
    boxes = scene_boxes(device)
    points, strides, labels, (lab, assigned, _) = _targets(head, boxes, cam_k, cam2ref)
    lab, assigned = lab[0], assigned[0]
    cams, locs = (lab < 10).nonzero(as_tuple=True)
    assert len(cams) > 0
    gt = assigned[cams, locs]
    # Every box is assigned somewhere, and the box 12 m ahead is seen by the front camera.
    seen = {tuple(b.tolist()) for b in boxes[:, :3]}
    assert {tuple(b.tolist()) for b in gt[:, :3]} == seen
    t = head.bbox_coder.encode(gt, points[locs], strides[locs], cam_k[cams], cam2ref[cams])
    out = head.bbox_coder.decode(t["offset"], t["depth"], t["log_size"], t["yaw"], t["dir"], t["velo"],
                                 points[locs], strides[locs], cam_k[cams], cam2ref[cams])
    assert torch.allclose(out[:, :6], gt[:, :6], atol=1e-3)
    assert (torch.remainder(out[:, 6] - gt[:, 6] + math.pi, 2 * math.pi) - math.pi).abs().max() < 1e-4
    ok = torch.isfinite(gt[:, 7:]).all(dim=1)  # a NaN velocity component stays NaN (masked in the loss)
    assert not ok.all() and torch.isnan(out[~ok, 7:]).all()
    assert torch.allclose(out[ok, 7:], gt[ok, 7:], atol=1e-4)


def _oracle_outputs(head, boxes, labels, cam_k, cam2ref):
    """Raw head outputs that encode exactly the targets of ``boxes`` (fusion weight 1)."""
    feats = _feats(device=boxes.device)
    points, strides, ranges = head.points(feats)
    lab, assigned, _ = head.get_targets(points, strides, ranges, [boxes], [labels], cam_k[None],
                                        cam2ref[None], (IMG_H, IMG_W))
    lab, assigned = lab[0], assigned[0]
    N, P = lab.shape
    dev = dict(device=boxes.device)
    outs = dict(cls=torch.full((N, P, 10), -10.0, **dev), offset=torch.zeros(N, P, 2, **dev),
                depth=torch.zeros(N, P, 1, **dev), depth_cls=torch.zeros(N, P, head.bbox_coder.num_depth_bins, **dev),
                log_size=torch.zeros(N, P, 3, **dev), yaw=torch.zeros(N, P, 1, **dev), dir=torch.zeros(N, P, 2, **dev),
                velo=torch.zeros(N, P, 2, **dev), centerness=torch.full((N, P, 1), 10.0, **dev))
    cams, locs = (lab < 10).nonzero(as_tuple=True)
    t = head.bbox_coder.encode(assigned[cams, locs], points[locs], strides[locs], cam_k[cams], cam2ref[cams])
    outs["cls"][cams, locs, lab[cams, locs]] = 10.0
    outs["offset"][cams, locs] = t["offset"]
    outs["depth"][cams, locs, 0] = t["depth"].log()
    outs["log_size"][cams, locs] = t["log_size"]
    outs["yaw"][cams, locs, 0] = t["yaw"]
    outs["dir"][cams, locs, t["dir"]] = 10.0
    outs["velo"][cams, locs] = torch.nan_to_num(t["velo"])
    with torch.no_grad():
        head.fuse_lambda.fill_(30.0)
    h, w = IMG_H // 16, IMG_W // 16
    return {k: [v.transpose(1, 2).reshape(N, -1, h, w)] for k, v in outs.items()}


@pytest.mark.parametrize("with_bda,flip", [(False, False), (True, False), (False, True)])
def test_oracle_outputs_predict_ground_truth_once(with_bda, flip, device):
    """Decoding perfect outputs gives each GT box exactly once (NMS merges locations and cameras),
    in the frame of ``cam2ref`` (bda applied; ``undo_bda``, what ``BaseDetector.predict`` calls,
    brings them back to the reference frame), for flipped images too."""
    head = make_head().to(device)
    cam_k, cam2ref = rig(device)
    if flip:
        cam_k = FLIP.to(device) @ cam_k
    boxes = torch.nan_to_num(scene_boxes(device))
    labels = torch.tensor([0, 3, 8, 9, 1], device=device)
    bda = torch.eye(4, device=device)
    if with_bda:
        a = 0.4
        bda[:2, :2] = torch.tensor([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]], device=device)
        bda[1] *= -1  # with a flip
    aug_boxes = transform_boxes(boxes, bda)
    outs = _oracle_outputs(head, aug_boxes, labels, cam_k, bda @ cam2ref)
    (raw,) = head.predict_by_outputs(outs, cam_k[None], (bda @ cam2ref)[None])
    raw_order = torch.cdist(raw["boxes"][:, :2], aug_boxes[:, :2]).argmin(dim=1)
    assert torch.allclose(raw["boxes"][:, :3], aug_boxes[raw_order, :3], atol=1e-3)
    (res,) = undo_bda([raw], bda[None])
    assert res["boxes"].shape == (5, 9)
    order = torch.cdist(res["boxes"][:, :2], boxes[:, :2]).argmin(dim=1)
    assert sorted(order.tolist()) == [0, 1, 2, 3, 4]
    assert torch.allclose(res["boxes"][:, :6], boxes[order, :6], atol=1e-3)
    yaw_err = torch.remainder(res["boxes"][:, 6] - boxes[order, 6] + math.pi, 2 * math.pi) - math.pi
    assert yaw_err.abs().max() < 1e-3
    assert torch.allclose(res["boxes"][:, 7:], boxes[order, 7:], atol=1e-3)
    assert torch.equal(res["labels"], labels[order])
    assert (res["scores"] > 0.99).all()


def test_loss_is_small_for_oracle_outputs_and_finite_for_random(device):
    head = make_head().to(device)
    cam_k, cam2ref = rig(device)
    boxes = scene_boxes(device)
    labels = torch.arange(5, device=device)
    outs = _oracle_outputs(head, boxes, labels, cam_k, cam2ref)
    losses = head.loss_by_outputs(outs, cam_k[None], cam2ref[None], (IMG_H, IMG_W), [boxes], [labels])
    assert losses["num_pos"].item() > 0
    for key in ["loss_offset", "loss_depth", "loss_fused_depth", "loss_log_size", "loss_yaw", "loss_velo"]:
        assert losses[key].item() < 1e-6, key
    assert losses["loss_cls"].item() < 1e-3 and losses["loss_dir"].item() < 1e-3
    random = make_head().to(device).loss(_feats(device=device), cam_k[None], cam2ref[None], (IMG_H, IMG_W),
                                         [boxes], [labels])
    assert all(torch.isfinite(v) for v in random.values())
    assert random["loss_offset"].item() > 1e-3
    empty = make_head().to(device).loss(_feats(device=device), cam_k[None], cam2ref[None], (IMG_H, IMG_W),
                                        [torch.zeros(0, 9, device=device)],
                                        [torch.zeros(0, dtype=torch.long, device=device)])
    assert empty["num_pos"].item() == 0 and all(torch.isfinite(v) for v in empty.values())


def test_nms_bev_is_class_aware(device):
    boxes = torch.tensor([[0.0, 0, 0, 4, 2, 1.5, 0, 0, 0],
                          [0.2, 0, 0, 4, 2, 1.5, 0, 0, 0],      # overlaps box 0 (IoU 0.9)
                          [0.2, 0, 0, 4, 2, 1.5, 0, 0, 0],      # same, other class
                          [10.0, 0, 0, 4, 2, 1.5, 0, 0, 0]], device=device)
    scores = torch.tensor([0.5, 0.9, 0.8, 0.1], device=device)
    labels = torch.tensor([0, 0, 1, 0], device=device)
    assert nms_bev(boxes, scores, labels, 0.5).tolist() == [1, 2, 3]
    assert nms_bev(boxes, scores, labels, 0.95).tolist() == [1, 2, 0, 3]


def test_config_errors_are_clear():
    with pytest.raises(ValueError, match="regress_ranges"):
        make_head(strides=(8, 16))
    with pytest.raises(ValueError, match="code_weights"):
        make_head(code_weights=dict(offset=1.0))
    with pytest.raises(ValueError, match="feature levels"):
        make_head().points(_feats() * 2)


def test_two_levels_split_boxes_by_regress_range(device):
    """With strides (8, 16), a near 4 m cube (2D extent +-20 px) goes to the coarse level and a
    small far box to the fine one."""
    head = make_head(strides=(8, 16), regress_ranges=((-1.0, 12.0), (12.0, 1e8))).to(device)
    cam_k, cam2ref = rig(device)
    boxes = torch.tensor([[11.0, 0.0, 1.5, 4.0, 4.0, 4.0, 0.0, 0.0, 0.0],
                          [31.0, 6.0, 1.5, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]], device=device)
    feats = [torch.randn(6, 32, IMG_H // 8, IMG_W // 8).to(device),
             torch.randn(6, 32, IMG_H // 16, IMG_W // 16).to(device)]
    points, strides, ranges = head.points(feats)
    assert points.shape[0] == 12 * 20 + 6 * 10 and points[240].tolist() == [8.0, 8.0]
    labels, assigned, _ = head.get_targets(points, strides, ranges, [boxes], [torch.tensor([0, 8], device=device)],
                                           cam_k[None], cam2ref[None], (IMG_H, IMG_W))
    front = labels[0, 0]
    assert set(strides[front == 0].tolist()) == {16.0}
    assert set(strides[front == 8].tolist()) == {8.0}
    out = head.loss([f for f in feats], cam_k[None], cam2ref[None], (IMG_H, IMG_W), [boxes],
                    [torch.tensor([0, 8], device=device)])
    assert all(torch.isfinite(v) for v in out.values())


def test_mixed_precision_keeps_targets_in_float32(device):
    head = make_head().to(device)
    cam_k, cam2ref = rig(device)
    boxes, labels = scene_boxes(device), torch.arange(5, device=device)
    with torch.autocast(device.type, dtype=torch.bfloat16):
        feats = [torch.nn.functional.conv2d(_feats(device=device)[0],
                                            torch.eye(32, device=device)[..., None, None])]  # bf16 maps
        assert feats[0].dtype == torch.bfloat16
        points, _, _ = head.points(feats)
        losses = head.loss(feats, cam_k[None], cam2ref[None], (IMG_H, IMG_W), [boxes], [labels])
        (res,) = head.predict(feats, cam_k[None], cam2ref[None])
    assert points.dtype == torch.float32
    assert all(torch.isfinite(v.float()) for v in losses.values())
    assert res["boxes"].dtype == torch.float32 and torch.isfinite(res["boxes"]).all()


def test_no_box_above_the_score_threshold_gives_empty_predictions(device):
    head = make_head(test_cfg=dict(nms_pre=10, score_thr=1.1, nms_thr=0.1, max_num=5)).to(device)
    cam_k, cam2ref = rig(device)
    (res,) = head.predict(_feats(device=device), cam_k[None], cam2ref[None])
    assert res["boxes"].shape == (0, 9) and res["scores"].shape == (0,) and res["labels"].shape == (0,)
