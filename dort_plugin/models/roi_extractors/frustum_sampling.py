"""Sampling the 2.5D frustum (depth probability ⊗ context) at continuous 3D points.

The lifted frustum of a camera is ``F[c, d, v, u] = depth[d, v, u] * context[c, v, u]``. Sampling
it trilinearly at a point ``(u, v, d)`` (feature-cell coordinates) gives the same value as
``grid_sample(F, ..., align_corners=True, padding_mode='zeros')`` on the materialised volume, but
the volume (C x D x h x w per camera) is never built: each of the four bilinear image corners
contributes ``w_s * context_s * sum_k(w_k * depth_{s,k})``. Only (point, camera) pairs in which the
point is visible are gathered, so the cost is proportional to the number of sampled points (i.e. to
the number of objects), not to the size of the frustum or the detection range.

The four context rows of a sample and their scalar weights are one weighted sum of embedding
rows, which ``F.embedding_bag`` computes in one fused pass (forward and backward), without the
(M, C) intermediates of four separate gathers; the same call also sums the samples of several
cameras into one point (:func:`pool_lifted_frustum`'s ``bag``).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def frustum_corners(depth: torch.Tensor, view_index: torch.Tensor, coords: torch.Tensor) -> tuple:
    """The four bilinear image corners of each sample: which context row each reads, and its weight
    (bilinear weight x the depth probability interpolated along depth there).

    Args:
        depth: (V, D, h, w) depth probabilities of V camera views.
        view_index: (M,) long, which view each sample reads.
        coords: (M, 3) continuous ``(u, v, d)`` in feature-cell units (cell centres at integers).

    Returns:
        rows (M, 4) long, into the views' context flattened to (V * h * w, C), and weights (M, 4);
        corners outside the map weigh zero, as ``padding_mode='zeros'``.
    """
    num_views, num_bins, h, w = depth.shape
    u, v, d = coords.unbind(-1)
    u0, v0, d0 = u.floor(), v.floor(), d.floor()
    fu, fv, fd = u - u0, v - v0, d - d0
    uu = torch.stack([u0, u0 + 1, u0, u0 + 1], -1)                                   # (M, 4)
    vv = torch.stack([v0, v0, v0 + 1, v0 + 1], -1)
    bilinear = torch.stack([(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv], -1)
    inside = (uu >= 0) & (uu <= w - 1) & (vv >= 0) & (vv <= h - 1)
    pixel = (vv.clamp(0, h - 1) * w + uu.clamp(0, w - 1)).long()
    # Linear interpolation along depth at each image corner.
    depth_flat = depth.reshape(-1)
    interpolated = 0.0
    for dd, wk in ((0, 1 - fd), (1, fd)):
        kk = d0 + dd
        wk = torch.where((kk >= 0) & (kk <= num_bins - 1), wk, wk.new_zeros(()))
        flat = (view_index[:, None] * num_bins + kk.clamp(0, num_bins - 1).long()[:, None]) * (h * w) + pixel
        interpolated = interpolated + wk[:, None] * depth_flat[flat]
    weight = torch.where(inside, bilinear, bilinear.new_zeros(())) * interpolated
    return view_index[:, None] * (h * w) + pixel, weight


def pool_lifted_frustum(depth: torch.Tensor, context: torch.Tensor, view_index: torch.Tensor,
                        coords: torch.Tensor, bag: torch.Tensor | None = None, num_bags: int | None = None,
                        weight: torch.Tensor | None = None) -> torch.Tensor:
    """Weighted sums of trilinear samples of ``depth ⊗ context`` over bags of samples.

    Args:
        depth: (V, D, h, w) depth probabilities of V camera views.
        context: (V, C, h, w) context features of the same views.
        view_index: (M,) long, which view each sample reads.
        coords: (M, 3) continuous ``(u, v, d)`` in feature-cell units (cell centres at integers).
            Corners outside the map contribute zero, as ``padding_mode='zeros'``.
        bag: (M,) long, **non-decreasing**: the output row each sample adds to (None: each sample
            is its own row).
        num_bags: rows of the output (with ``bag``); a bag without samples is zero.
        weight: (M,) factor of each sample in its bag's sum (None: 1).

    Returns:
        (num_bags, C), or (M, C) without ``bag`` (differentiable w.r.t. ``depth`` and ``context``).
    """
    rows, corner_weight = frustum_corners(depth, view_index, coords)
    if weight is not None:
        corner_weight = corner_weight * weight[:, None]
    num_views, channels, h, w = context.shape
    table = context.permute(0, 2, 3, 1).reshape(num_views * h * w, channels)
    dtype = torch.promote_types(table.dtype, corner_weight.dtype)   # e.g. float16 features, float32 weights
    table, corner_weight = table.to(dtype), corner_weight.to(dtype)
    if bag is None:
        return F.embedding_bag(rows, table, per_sample_weights=corner_weight, mode="sum")
    counts = torch.bincount(bag, minlength=num_bags)
    offsets = 4 * (counts.cumsum(0) - counts)   # where each bag's corners start
    return F.embedding_bag(rows.flatten(), table, offsets, per_sample_weights=corner_weight.flatten(), mode="sum")


def sample_lifted_frustum(depth: torch.Tensor, context: torch.Tensor, view_index: torch.Tensor,
                          coords: torch.Tensor) -> torch.Tensor:
    """Trilinear samples (M, C) of ``depth ⊗ context`` at (view, u, v, d) locations: see
    :func:`pool_lifted_frustum` (one sample per row)."""
    return pool_lifted_frustum(depth, context, view_index, coords)
