"""Sum-pooling of lifted frustum features into a BEV grid, in pure PyTorch (``index_add_``)."""
from __future__ import annotations

import torch


def grid_size(bound) -> int:
    """Number of cells of an axis ``bound = (min, max, step)``."""
    lo, hi, step = bound
    return int(round((hi - lo) / step))


def voxel_pool(points: torch.Tensor, feats: torch.Tensor, xbound, ybound, zbound) -> torch.Tensor:
    """Sum the features of all points that fall into each BEV cell.

    A point at ``(x, y, z)`` lands in column ``floor((x - xmin) / dx)`` and row
    ``floor((y - ymin) / dy)``; points outside ``[min, max)`` on any axis (``z`` included, whose
    range is one slab) are dropped.

    Args:
        points: ``(B, P, 3)`` point coordinates in metres.
        feats: ``(B, P, C)`` features of the points.
        xbound, ybound, zbound: ``(min, max, step)`` of each axis.

    Returns:
        ``(B, C, ny, nx)`` BEV features (row = y, column = x).
    """
    b, p, c = feats.shape
    nx, ny = grid_size(xbound), grid_size(ybound)
    ix = torch.floor((points[..., 0] - xbound[0]) / xbound[2]).long()
    iy = torch.floor((points[..., 1] - ybound[0]) / ybound[2]).long()
    z = points[..., 2]
    keep = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny) & (z >= zbound[0]) & (z < zbound[1])
    batch = torch.arange(b, device=points.device)[:, None].expand(b, p)
    # Dropped points go to one extra cell that is cut off afterwards: no masked copy of the
    # features (and of their gradient), the kept points summed in the same order as before.
    flat = ((batch * ny + iy) * nx + ix).where(keep, b * ny * nx)
    out = feats.new_zeros(b * ny * nx + 1, c)
    out.index_add_(0, flat.reshape(-1), feats.reshape(-1, c))
    return out[:-1].view(b, ny, nx, c).permute(0, 3, 1, 2).contiguous()
