"""Exact rotated IoU of boxes ``(N, 9)``: bird's-eye view and 3D, numpy or torch.

The intersection of two convex polygons is the convex polygon whose vertices are (a) the
vertices of each polygon inside the other and (b) the crossing points of their edges; ordering
those candidates by angle around their mean and applying the shoelace formula gives its exact
area. Everything is vectorised over polygon pairs (fixed candidate slots plus a validity mask, no
loop per pair). Pairwise (N, M) variants only evaluate pairs whose circumscribed circles overlap.
Torch inputs give differentiable results on their own device.
"""
from __future__ import annotations

import math

from dort_plugin.structures.backend import arange_like, cast_like, clamp_min, eps_for, namespace, nonzero_2d
from dort_plugin.structures.boxes import H, L, W, X, Y, Z, bev_corners, check_boxes


def _edges(xp, p):
    """Edge vectors (P, K, 2) of polygons (P, K, 2): successor minus vertex (a roll by slicing)."""
    return xp.concatenate([p[:, 1:], p[:, :1]], 1) - p


def convex_intersection_area(pa, pb):
    """Area of the intersection of convex polygons, vectorised over leading dims.

    Args:
        pa: (..., K, 2) vertices, counter-clockwise.
        pb: (..., M, 2) vertices, counter-clockwise; leading dims broadcast against ``pa``'s.

    Returns:
        (...) intersection areas.
    """
    xp = namespace(pa, pb)
    lead = tuple(pa.shape[:-2])
    k, m = pa.shape[-2], pb.shape[-2]
    if tuple(pb.shape[:-2]) != lead:
        lead = tuple(xp.broadcast_shapes(pa.shape[:-2], pb.shape[:-2]))
        pa, pb = xp.broadcast_to(pa, lead + (k, 2)), xp.broadcast_to(pb, lead + (m, 2))
    # Flatten the leading dims into one pair axis P, split x and y (cheap indexing below).
    pa, pb = pa.reshape(-1, k, 2), pb.reshape(-1, m, 2)
    tol = eps_for(pa)
    # Work relative to a vertex of a: float32 keeps its precision far from the frame's origin.
    origin = pa[:, :1, :]
    pa, pb = pa - origin, pb - origin
    ax, ay, bx, by = pa[..., 0], pa[..., 1], pb[..., 0], pb[..., 1]   # (P, K) and (P, M)
    ea, eb = _edges(xp, pa), _edges(xp, pb)
    eax, eay = ea[:, :, None, 0], ea[:, :, None, 1]                    # (P, K, 1)
    ebx, eby = eb[:, None, :, 0], eb[:, None, :, 1]                    # (P, 1, M)
    len_a, len_b = xp.sqrt(eax * eax + eay * eay), xp.sqrt(ebx * ebx + eby * eby)

    # a_i - b_j for every vertex pair (P, K, M), and its cross products with both edges.
    dx, dy = ax[:, :, None] - bx[:, None, :], ay[:, :, None] - by[:, None, :]
    cross_b = ebx * dy - eby * dx      # > 0: a_i left of (inside) b's edge j
    cross_a = eax * dy - eay * dx      # < 0: b_j left of (inside) a's edge i
    a_in_b = (cross_b >= -tol * len_b).all(-1)                         # (P, K)
    b_in_a = (cross_a <= tol * len_a).all(-2)                          # (P, M)

    # Edge crossings a_i + t * ea_i = b_j + s * eb_j, with t = cross_b / den, s = cross_a / den.
    den = eax * eby - eay * ebx                                        # (P, K, M)
    parallel = xp.abs(den) <= tol * len_a * len_b
    den = xp.where(parallel, 1.0, den)                                 # finite gradients
    t, s = cross_b / den, cross_a / den
    rel = tol / xp.maximum(len_a, len_b)
    crossing = ~parallel & (t >= -rel) & (t <= 1 + rel) & (s >= -rel) & (s <= 1 + rel)

    num_pairs, n = pa.shape[0], k + m + k * m
    cx = xp.concatenate([ax, bx, (ax[:, :, None] + t * eax).reshape(num_pairs, k * m)], 1)
    cy = xp.concatenate([ay, by, (ay[:, :, None] + t * eay).reshape(num_pairs, k * m)], 1)
    valid = xp.concatenate([a_in_b, b_in_a, crossing.reshape(num_pairs, k * m)], 1)

    # Order the valid candidates by angle around their mean (inside the convex intersection);
    # invalid slots sort last and are replaced by the first vertex (zero-area degenerate edges).
    validf = cast_like(valid, cx)
    count = validf.sum(-1)
    norm = xp.where(count > 1, count, 1.0)
    cx = cx - ((cx * validf).sum(-1) / norm)[:, None]
    cy = cy - ((cy * validf).sum(-1) / norm)[:, None]
    order = xp.argsort(xp.where(valid, xp.arctan2(cy, cx), 10.0), axis=-1)  # 10 > pi: last
    flat = order + arange_like(num_pairs, order)[:, None] * n
    cx, cy = cx.reshape(-1)[flat], cy.reshape(-1)[flat]                # (P, n) sorted
    is_valid = arange_like(n, order)[None, :] < count[:, None]
    cx, cy = xp.where(is_valid, cx, cx[:, :1]), xp.where(is_valid, cy, cy[:, :1])
    # Shoelace over the sorted ring (the closing edge last-to-first included).
    area = 0.5 * ((cx[:, :-1] * cy[:, 1:] - cx[:, 1:] * cy[:, :-1]).sum(-1)
                  + cx[:, -1] * cy[:, 0] - cx[:, 0] * cy[:, -1])
    area = xp.where((count >= 3) & (area > 0), area, 0.0)
    return area.reshape(lead)


def _overlap_z(a, b):
    """Vertical overlap (...) of boxes broadcast against each other (gravity-centre z)."""
    xp = namespace(a, b)
    top = xp.minimum(a[..., Z] + a[..., H] / 2, b[..., Z] + b[..., H] / 2)
    bottom = xp.maximum(a[..., Z] - a[..., H] / 2, b[..., Z] - b[..., H] / 2)
    return clamp_min(top - bottom, 0.0)


def _aligned(a, b, mode: str):
    """IoU of ``a[i]`` with ``b[i]`` (N,) in ``'bev'`` or ``'3d'``."""
    xp = namespace(a, b)
    corners = bev_corners(xp.concatenate([a[:, :9], b[:, :9]], axis=0))  # one call for both
    inter = convex_intersection_area(corners[:len(a)], corners[len(a):])
    area_a, area_b = a[:, L] * a[:, W], b[:, L] * b[:, W]
    if mode == "3d":
        inter = inter * _overlap_z(a, b)
        area_a, area_b = area_a * a[:, H], area_b * b[:, H]
    union = area_a + area_b - inter
    eps = eps_for(a)
    return inter / clamp_min(union, eps)


def _lens_lower(r1, r2, d):
    """A lower bound of the area of the intersection (the lens) of circles of radii ``r1``, ``r2``
    whose centres are ``d`` apart: the largest circle that fits in both, of radius
    ``(r1 + r2 - d) / 2`` (at most the smaller circle); no trigonometry."""
    xp = namespace(r1, r2, d)
    inner = xp.minimum(clamp_min(r1 + r2 - d, 0.0), 2.0 * xp.minimum(r1, r2))
    return (math.pi / 4) * inner * inner


def _lens_upper(r1, r2, d):
    """An upper bound of the lens area of :func:`_lens_lower`: the lens lies in the rectangle as long
    as its extent along the centre line (``r1 + r2 - d``) and as wide as the smaller circle, and
    in the smaller circle."""
    xp = namespace(r1, r2, d)
    small = xp.minimum(r1, r2)
    return small * xp.minimum(2.0 * clamp_min(r1 + r2 - d, 0.0), math.pi * small)


def _circumradius(boxes):
    """Radius (N,) of each footprint's circumscribed circle (half its diagonal)."""
    return namespace(boxes).sqrt(boxes[:, L] ** 2 + boxes[:, W] ** 2) / 2


def overlap_stats(boxes):
    """Per-box quantities (6, N) of the cheap overlap tests: inscribed and circumscribed BEV radii,
    footprint area, volume, top and bottom z. Computed once per box, gathered per pair."""
    boxes = check_boxes(boxes)
    xp = namespace(boxes)
    length, width, height, z = boxes[:, L], boxes[:, W], boxes[:, H], boxes[:, Z]
    area = length * width
    return xp.stack([xp.minimum(length, width) / 2, _circumradius(boxes),
                     area, area * height, z + height / 2, z - height / 2])


def iou_3d_bounds_of(stats_a, stats_b, d):
    """:func:`iou_3d_bounds` from the pairs' :func:`overlap_stats` (6, P) and centre distances (P,)."""
    xp = namespace(stats_a, stats_b, d)
    r_a, big_a, area_a, vol_a, top_a, bottom_a = stats_a
    r_b, big_b, area_b, vol_b, top_b, bottom_b = stats_b
    inner = _lens_lower(r_a, r_b, d)
    outer = xp.minimum(_lens_upper(big_a, big_b, d), xp.minimum(area_a, area_b))
    dz = clamp_min(xp.minimum(top_a, top_b) - xp.maximum(bottom_a, bottom_b), 0.0)
    vol = vol_a + vol_b
    eps = eps_for(d)

    def iou(inter_bev):
        inter = inter_bev * dz
        return inter / clamp_min(vol - inter, eps)

    return iou(inner), iou(outer)


def iou_3d_bounds(a, b):
    """Cheap lower and upper bounds (N,) of :func:`iou_3d_aligned` of ``a[i]`` and ``b[i]``.

    A footprint contains its inscribed circle and lies in its circumscribed one, so a lower bound
    of the overlap of the inscribed circles bounds the BEV intersection from below and an upper
    bound of that of the circumscribed ones (capped by the smaller footprint) from above; the
    vertical overlap is exact. Used to decide IoU thresholds without the polygon clipping for most
    pairs (a few array operations: the tracker runs this on every frame).

    Returns:
        lower, upper: (N,) with ``lower <= iou_3d_aligned(a, b) <= upper``.
    """
    a, b = check_boxes(a, "a"), check_boxes(b, "b")
    xp = namespace(a, b)
    dx, dy = a[:, X] - b[:, X], a[:, Y] - b[:, Y]
    return iou_3d_bounds_of(overlap_stats(a), overlap_stats(b), xp.sqrt(dx * dx + dy * dy))


def close_pairs(xa, ya, ra, xb, yb, rb):
    """Index pairs ``(ia, ib)`` of circles that meet, in row-major order, and their squared centre
    distances (P,).

    Args:
        xa, ya, ra: (N,) centres and radii of the first set; xb, yb, rb: (M,) of the second.
    """
    dx = xa[:, None] - xb[None, :]
    dy = ya[:, None] - yb[None, :]
    d2 = dx * dx + dy * dy
    reach = ra[:, None] + rb[None, :]
    ia, ib = nonzero_2d(d2 < reach * reach)
    return ia, ib, d2[ia, ib]


def candidate_pairs(a, b, mode: str = "bev"):
    """Index pairs ``(ia, ib)`` of boxes that may overlap (every other pair has IoU 0).

    A pair is a candidate when the circumscribed BEV circles intersect and, in ``'3d'``, the
    vertical extents too.

    Args:
        a: (N, 9) boxes; b: (M, 9) boxes of the same array type.
        mode: ``'bev'`` or ``'3d'``.

    Returns:
        ia, ib: (P,) integer indices into ``a`` and ``b``, in row-major order.
    """
    ia, ib, _ = close_pairs(a[:, X], a[:, Y], _circumradius(a), b[:, X], b[:, Y], _circumradius(b))
    if mode == "3d" and len(ia):
        keep = _overlap_z(a[ia], b[ib]) > 0
        ia, ib = ia[keep], ib[keep]
    return ia, ib


def _pairwise(a, b, mode: str):
    """IoU (N, M) of every box of ``a`` with every box of ``b``, on candidate pairs only."""
    a, b = check_boxes(a, "a"), check_boxes(b, "b")
    if type(a) is not type(b):
        raise TypeError("a and b must both be numpy arrays or both torch tensors")
    xp = namespace(a, b)
    ia, ib = candidate_pairs(a, b, mode)
    out = xp.zeros_like(a[:, None, 0] * b[None, :, 0])
    if len(ia):
        out[ia, ib] = _aligned(a[ia], b[ib], mode)
    return out


def bev_iou(a, b):
    """Rotated bird's-eye-view IoU (N, M) of boxes ``a`` (N, 9) and ``b`` (M, 9)."""
    return _pairwise(a, b, "bev")


def iou_3d(a, b):
    """3D IoU (N, M) of yaw-rotated boxes ``a`` (N, 9) and ``b`` (M, 9)."""
    return _pairwise(a, b, "3d")


def bev_iou_aligned(a, b):
    """Rotated bird's-eye-view IoU (N,) of ``a[i]`` with ``b[i]`` (both (N, 9))."""
    return _aligned(check_boxes(a, "a"), check_boxes(b, "b"), "bev")


def iou_3d_aligned(a, b):
    """3D IoU (N,) of ``a[i]`` with ``b[i]`` (both (N, 9))."""
    return _aligned(check_boxes(a, "a"), check_boxes(b, "b"), "3d")
