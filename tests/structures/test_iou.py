import math

import numpy as np
import pytest
import torch
import trimesh
from shapely.geometry import Polygon

from dort_plugin.structures.boxes import bev_corners, box_corners
from dort_plugin.structures.iou import (
    bev_iou,
    bev_iou_aligned,
    convex_intersection_area,
    iou_3d,
    iou_3d_aligned,
    iou_3d_bounds_pair,
    iou_3d_pair,
)


def box(x=0.0, y=0.0, z=0.0, l=1.0, w=1.0, h=1.0, yaw=0.0):
    return np.array([[x, y, z, l, w, h, yaw, 0.0, 0.0]])


def random_boxes(rng, n, spread=3.0):
    boxes = np.zeros((n, 9))
    boxes[:, :2] = rng.uniform(-spread, spread, (n, 2))
    boxes[:, 2] = rng.uniform(-1, 1, n)
    boxes[:, 3:6] = rng.uniform(0.5, 4, (n, 3))
    boxes[:, 6] = rng.uniform(-math.pi, math.pi, n)
    return boxes


@pytest.mark.parametrize("as_tensor", [False, True])
def test_hand_computed_cases(as_tensor):
    conv = (lambda b: torch.tensor(b, dtype=torch.float32)) if as_tensor else (lambda b: b)
    tol = 1e-5 if as_tensor else 1e-12

    def iou(a, b, fn=bev_iou):
        return float(fn(conv(a), conv(b))[0, 0])

    assert iou(box(), box()) == pytest.approx(1.0, abs=tol)
    assert iou(box(), box(x=3.0)) == 0.0
    assert iou(box(), box(x=1.0)) == pytest.approx(0.0, abs=tol)      # touching edges
    assert iou(box(), box(x=0.5)) == pytest.approx(1 / 3, abs=tol)     # half overlap
    # Unit square and the same square turned 45 degrees: a regular octagon of area 2(sqrt2 - 1).
    octagon = 2 * (math.sqrt(2) - 1)
    assert iou(box(), box(yaw=math.pi / 4)) == pytest.approx(octagon / (2 - octagon), abs=tol)
    # A square turned by 90 degrees is the same square.
    assert iou(box(l=2.0, w=1.0), box(l=1.0, w=2.0, yaw=math.pi / 2)) == pytest.approx(1, abs=tol)
    # Small box inside a big one.
    assert iou(box(l=4, w=4), box(l=1, w=2, yaw=0.3)) == pytest.approx(2 / 16, abs=tol)
    # Identical footprints, shifted up by half their height: 3D IoU 1/3, BEV IoU 1.
    assert iou(box(), box(z=0.5), iou_3d) == pytest.approx(1 / 3, abs=tol)
    assert iou(box(), box(z=0.5)) == pytest.approx(1.0, abs=tol)
    assert iou(box(), box(z=1.5), iou_3d) == 0.0


def shapely_bev_iou(a, b):
    ca, cb = bev_corners(a), bev_corners(b)
    out = np.zeros((len(a), len(b)))
    for i in range(len(a)):
        pa = Polygon(ca[i])
        for j in range(len(b)):
            pb = Polygon(cb[j])
            inter = pa.intersection(pb).area
            out[i, j] = inter / (pa.area + pb.area - inter)
    return out


def test_bev_iou_random_vs_shapely():
    rng = np.random.default_rng(0)
    a, b = random_boxes(rng, 40), random_boxes(rng, 50)
    expected = shapely_bev_iou(a, b)
    assert (expected > 0).mean() > 0.2  # the random layout does overlap
    np.testing.assert_allclose(bev_iou(a, b), expected, atol=1e-10)
    got32 = bev_iou(torch.tensor(a, dtype=torch.float32), torch.tensor(b, dtype=torch.float32))
    assert got32.dtype == torch.float32
    np.testing.assert_allclose(got32.numpy(), expected, atol=1e-5)
    np.testing.assert_allclose(bev_iou_aligned(a, b[:40]), np.diag(expected[:, :40]), atol=1e-10)


def _planes(corners):
    """Outward face normals and offsets (6, 3), (6,) of a box from its corners (8, 3)."""
    centre = corners.mean(0)
    faces = [(0, 1, 2), (4, 5, 6), (0, 3, 7), (1, 2, 6), (0, 1, 5), (2, 3, 7)]
    normals = []
    for i, j, k in faces:
        n = np.cross(corners[j] - corners[i], corners[k] - corners[i])
        n /= np.linalg.norm(n)
        normals.append(n if n @ (corners[i] - centre) > 0 else -n)
    normals = np.array(normals)
    return normals, np.array([n @ corners[f[0]] for n, f in zip(normals, faces)])


def polytope_intersection_volume(ca, cb):
    """Volume of the intersection of two boxes by their corners, as a 3D convex hull (trimesh)."""
    edges = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
             (0, 4), (1, 5), (2, 6), (3, 7)]
    points = []
    for p, q in ((ca, cb), (cb, ca)):
        normals, offsets = _planes(q)
        inside = lambda x: np.all(x @ normals.T <= offsets + 1e-9, axis=-1)  # noqa: E731
        points.append(p[inside(p)])
        for i, j in edges:
            d = p[j] - p[i]
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (offsets - normals @ p[i]) / (normals @ d)
            t = t[np.isfinite(t) & (t >= 0) & (t <= 1)]
            hits = p[i] + t[:, None] * d
            points.append(hits[inside(hits)])
    points = np.concatenate(points)
    if len(points) < 4 or np.linalg.matrix_rank(points - points[0], tol=1e-9) < 3:
        return 0.0
    return trimesh.convex.convex_hull(points).volume


def test_iou_3d_random_vs_trimesh_polytope():
    rng = np.random.default_rng(1)
    a, b = random_boxes(rng, 25), random_boxes(rng, 25)
    ca, cb = box_corners(a), box_corners(b)
    vol_a, vol_b = np.prod(a[:, 3:6], 1), np.prod(b[:, 3:6], 1)
    expected = np.zeros((25, 25))
    for i in range(25):
        for j in range(25):
            inter = polytope_intersection_volume(ca[i], cb[j])
            expected[i, j] = inter / (vol_a[i] + vol_b[j] - inter)
    assert (expected > 0).mean() > 0.2
    np.testing.assert_allclose(iou_3d(a, b), expected, atol=1e-8)
    np.testing.assert_allclose(iou_3d_aligned(a, b), np.diag(expected), atol=1e-8)


def test_far_from_origin_float32_is_accurate():
    # Reference-frame coordinates of 100 m must not cost float32 its precision.
    a = box(x=100.0, y=-80.0, l=4.0, w=2.0, yaw=0.2)
    b = box(x=100.5, y=-80.2, l=4.0, w=2.0, yaw=0.5)
    expected = shapely_bev_iou(a, b)[0, 0]
    got = bev_iou(torch.tensor(a, dtype=torch.float32), torch.tensor(b, dtype=torch.float32))
    assert float(got[0, 0]) == pytest.approx(expected, abs=1e-5)


def test_torch_gradients_are_finite():
    rng = np.random.default_rng(2)
    a = torch.tensor(random_boxes(rng, 20), requires_grad=True)
    b = torch.tensor(random_boxes(rng, 20))
    iou = iou_3d(a, b)
    iou.sum().backward()
    assert torch.isfinite(a.grad).all() and a.grad.abs().sum() > 0
    # Identical boxes (parallel edges everywhere) stay finite too.
    c = b.clone().requires_grad_(True)
    iou_3d_aligned(c, b).sum().backward()
    assert torch.isfinite(c.grad).all()


def test_convex_intersection_area_general_polygons():
    triangle = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert convex_intersection_area(triangle, square) == pytest.approx(1.0)
    shifted = square + [1.0, 1.0]
    assert convex_intersection_area(triangle, shifted) == pytest.approx(0.0, abs=1e-12)
    # Broadcasting: one polygon against a batch.
    batch = np.stack([square, square + 0.5, square + 3])
    np.testing.assert_allclose(convex_intersection_area(triangle, batch), [1.0, 0.5, 0.0],
                               atol=1e-12)


def test_empty_inputs():
    empty = np.zeros((0, 9))
    assert bev_iou(empty, box()).shape == (0, 1)
    assert iou_3d(box(), empty).shape == (1, 0)


def iou_3d_bounds(a, b):
    """The compiled pair bounds over rows: lower, upper (N,)."""
    return np.array([iou_3d_bounds_pair(x, y) for x, y in zip(a, b)]).reshape(-1, 2).T


def test_iou_3d_bounds_bracket_the_exact_iou():
    rng = np.random.default_rng(4)
    a, b = random_boxes(rng, 400, spread=2.0), random_boxes(rng, 400, spread=2.0)
    b[:50] = a[:50] + rng.normal(0, 0.05, (50, 9)) * [1, 1, 1, 0, 0, 0, 1, 0, 0]  # near duplicates
    exact = iou_3d_aligned(a, b)
    lower, upper = iou_3d_bounds(a, b)
    assert np.all(lower <= exact + 1e-12) and np.all(exact <= upper + 1e-12)
    assert np.mean((lower > 0.1) | (upper <= 0.1)) > 0.5  # they decide most pairs at 0.1
    # Concentric unit cubes: inscribed discs give pi/4 of the footprint, the cap gives 1.
    lower, upper = iou_3d_bounds(box(), box())
    assert lower[0] == pytest.approx((math.pi / 4) / (2 - math.pi / 4)) and upper[0] == 1.0
    # Far apart: both bounds are 0.
    assert iou_3d_bounds(box(), box(x=5.0))[1][0] == 0.0


def test_compiled_pair_iou_equals_the_vectorised_one():
    rng = np.random.default_rng(11)
    a, b = random_boxes(rng, 300, spread=2.0), random_boxes(rng, 300, spread=2.0)
    b[:40] = a[:40]                                              # identical boxes: IoU 1
    b[40:60] = a[40:60] + [0, 0, 0, 0, 0, 0, np.pi / 2, 0, 0]      # turned by 90 degrees
    expected = iou_3d_aligned(a, b)
    got = np.array([iou_3d_pair(x, y) for x, y in zip(a, b)])
    np.testing.assert_allclose(got, expected, atol=1e-9)
    assert got[:40] == pytest.approx(1.0) and (expected > 0).sum() > 100
