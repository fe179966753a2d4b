"""Rigid transforms and rotations: the one place for quaternion and 4x4 helpers.

Conventions (see ``docs/conventions.md``): a transform ``a2b`` is a 4x4 homogeneous matrix that
maps points of frame ``a`` to frame ``b``; quaternions are ``[w, x, y, z]`` as nuScenes stores them.
All functions take and return float64 numpy arrays.
"""
from __future__ import annotations

import numpy as np


def quaternion_to_matrix(q) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion ``[w, x, y, z]`` (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(rot) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` (with ``w >= 0``) of a rotation matrix (3, 3)."""
    m = np.asarray(rot, dtype=np.float64)
    trace = np.trace(m)
    # Shepperd's method: pivot on the largest diagonal term for numerical stability.
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def yaw_to_quaternion(yaw) -> np.ndarray:
    """Quaternions ``[w, x, y, z]`` (..., 4) of rotations by ``yaw`` (...,) radians about +z."""
    half = np.asarray(yaw, dtype=np.float64) / 2.0
    zero = np.zeros_like(half)
    return np.stack([np.cos(half), zero, zero, np.sin(half)], axis=-1)


def quaternion_yaw(q):
    """Yaw (radians, about +z, in [-pi, pi]) of the rotated +x axis, as the devkit computes it.

    Args:
        q: one quaternion ``[w, x, y, z]`` (4,) or several (N, 4), normalised first (as
            pyquaternion does). For rotations that are not purely about z this is the heading of
            the projected +x axis.

    Returns:
        a float for one quaternion, else (N,).
    """
    q = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(q) if q.ndim == 1 else np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q / norm, -1, 0)
    # First column of the rotation matrix: the image of +x.
    yaw = np.arctan2(2 * (x * y + z * w), 1 - 2 * (y * y + z * z))
    return float(yaw) if q.ndim == 1 else yaw


def make_transform(rotation=None, translation=None) -> np.ndarray:
    """4x4 transform from a rotation (3x3 matrix or ``[w, x, y, z]`` quaternion) and a translation."""
    t = np.eye(4)
    if rotation is not None:
        rotation = np.asarray(rotation, dtype=np.float64)
        t[:3, :3] = quaternion_to_matrix(rotation) if rotation.shape == (4,) else rotation
    if translation is not None:
        t[:3, 3] = np.asarray(translation, dtype=np.float64)
    return t


def invert_transform(t) -> np.ndarray:
    """Inverse of a rigid 4x4 transform (uses the rotation's transpose, exact for rigid motions)."""
    t = np.asarray(t, dtype=np.float64)
    inv = np.eye(4)
    inv[:3, :3] = t[:3, :3].T
    inv[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return inv


def apply_transform(t, points) -> np.ndarray:
    """Apply a 4x4 transform to points ``(..., 3)``."""
    points = np.asarray(points, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    out = points @ t[:3, :3].T
    out += t[:3, 3]  # in place: no second array of the points' size
    return out

