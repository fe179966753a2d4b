"""Exact rotated IoU of boxes ``(N, 9)``: bird's-eye view and 3D, numpy or torch.

The intersection of two convex polygons is the convex polygon whose vertices are (a) the
vertices of each polygon inside the other and (b) the crossing points of their edges; ordering
those candidates by angle around their mean and applying the shoelace formula gives its exact
area. Everything is vectorised over polygon pairs (fixed candidate slots plus a validity mask, no
loop per pair). Pairwise (N, M) variants only evaluate pairs whose circumscribed circles overlap.
Torch inputs give differentiable results on their own device.

For loops over a few pairs (the tracker's NMS), :func:`iou_3d_pair` and :func:`iou_3d_bounds_pair`
are compiled scalar versions for one pair of float64 boxes (``dort_plugin.utils.jit``).
"""
from __future__ import annotations

import math

import numpy as np

from dort_plugin.structures.backend import arange_like, cast_like, clamp_min, eps_for, namespace, nonzero_2d
from dort_plugin.structures.boxes import YAW, H, L, W, X, Y, Z, bev_corners, check_boxes
from dort_plugin.utils.jit import njit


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


def _circumradius(boxes):
    """Radius (N,) of each footprint's circumscribed circle (half its diagonal)."""
    return namespace(boxes).sqrt(boxes[:, L] ** 2 + boxes[:, W] ** 2) / 2


@njit
def iou_3d_bounds_pair(a, b):
    """Cheap lower and upper bounds of the 3D IoU of two boxes ``a``, ``b`` (9,) (float64).

    A footprint contains its inscribed circle and lies in its circumscribed one. The lower bound
    takes the largest disc that fits in both inscribed circles (radius ``(r_a + r_b - d) / 2``, at
    most the smaller circle); the upper bound the rectangle that holds the lens of the
    circumscribed circles (as long as their overlap along the centre line, as wide as the smaller
    circle, and within it), capped by the smaller footprint. The vertical overlap is exact. No
    trigonometry and no polygon clipping: the tracker's NMS decides most pairs with these alone.
    """
    dx, dy = a[X] - b[X], a[Y] - b[Y]
    d = math.sqrt(dx * dx + dy * dy)
    r_a, r_b = min(a[L], a[W]) / 2, min(b[L], b[W]) / 2
    big_a, big_b = math.sqrt(a[L] ** 2 + a[W] ** 2) / 2, math.sqrt(b[L] ** 2 + b[W] ** 2) / 2
    inner = min(max(r_a + r_b - d, 0.0), 2.0 * min(r_a, r_b))
    small = min(big_a, big_b)
    bev_lower = (math.pi / 4) * inner * inner
    bev_upper = min(small * min(2.0 * max(big_a + big_b - d, 0.0), math.pi * small),
                    min(a[L] * a[W], b[L] * b[W]))
    dz = max(min(a[Z] + a[H] / 2, b[Z] + b[H] / 2) - max(a[Z] - a[H] / 2, b[Z] - b[H] / 2), 0.0)
    vol = a[L] * a[W] * a[H] + b[L] * b[W] * b[H]
    lower, upper = bev_lower * dz, bev_upper * dz
    return lower / max(vol - lower, 1e-9), upper / max(vol - upper, 1e-9)


@njit
def _corners_around(box, ox, oy, out):
    """``box``'s BEV corners (4, 2) into ``out``, counter-clockwise, relative to ``(ox, oy)``."""
    c, s = math.cos(box[YAW]), math.sin(box[YAW])
    hl, hw = box[L] / 2, box[W] / 2
    for k, (u, v) in enumerate(((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))):
        out[k, 0] = box[X] - ox + c * u - s * v
        out[k, 1] = box[Y] - oy + s * u + c * v


@njit
def iou_3d_pair(a, b):
    """The exact 3D IoU of two yaw-rotated boxes ``a``, ``b`` (9,) (float64), compiled.

    The scalar counterpart of :func:`iou_3d_aligned` for one pair (the same value to rounding):
    ``a``'s footprint clipped by each edge of ``b``'s (Sutherland-Hodgman), the shoelace area of
    what is left, times the vertical overlap.
    """
    dz = min(a[Z] + a[H] / 2, b[Z] + b[H] / 2) - max(a[Z] - a[H] / 2, b[Z] - b[H] / 2)
    if dz <= 0:
        return 0.0
    clip, ring, spare = np.empty((4, 2)), np.empty((8, 2)), np.empty((8, 2))
    _corners_around(a, a[X], a[Y], ring)          # relative to a's centre: float precision
    _corners_around(b, a[X], a[Y], clip)
    n = 4
    for e in range(4):
        ex, ey = clip[e, 0], clip[e, 1]
        fx, fy = clip[(e + 1) % 4, 0] - ex, clip[(e + 1) % 4, 1] - ey
        m = 0
        for k in range(n):
            px, py = ring[k, 0], ring[k, 1]
            qx, qy = ring[(k + 1) % n, 0], ring[(k + 1) % n, 1]
            side_p = fx * (py - ey) - fy * (px - ex)    # >= 0: left of (inside) the edge
            side_q = fx * (qy - ey) - fy * (qx - ex)
            if side_p >= 0:
                spare[m, 0], spare[m, 1] = px, py
                m += 1
            if (side_p >= 0) != (side_q >= 0):        # the ring's edge crosses the clip line
                t = side_p / (side_p - side_q)
                spare[m, 0], spare[m, 1] = px + t * (qx - px), py + t * (qy - py)
                m += 1
        ring, spare, n = spare, ring, m
        if n < 3:
            return 0.0
    area = 0.0
    for k in range(n):
        area += ring[k, 0] * ring[(k + 1) % n, 1] - ring[(k + 1) % n, 0] * ring[k, 1]
    inter = max(area / 2, 0.0) * dz
    union = a[L] * a[W] * a[H] + b[L] * b[W] * b[H] - inter
    return inter / max(union, 1e-9)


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
