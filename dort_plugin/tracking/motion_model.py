"""Constant-velocity Kalman filter over BEV position and velocity, vectorised over tracks.

State per track ``[x, y, vx, vy]`` in the reference frame of the last processed frame. The
detector's velocity is measured along with its position (H = identity), so the filter smooths
the detector's noisy velocities instead of differencing positions.

All noises are isotropic in the ground plane (the same along x and y), so the 4x4 covariance is
always ``kron(P, I2)`` with one 2x2 covariance ``P`` of ``(position, velocity)`` shared by both
axes: prediction, update and rotation between ego frames keep that form (a rotation leaves
``kron(P, I2)`` unchanged). The filter therefore stores ``P`` (T, 2, 2) and is exactly the 4x4
filter at a fraction of the cost.
"""
from __future__ import annotations

import numpy as np

from dort_plugin.registry import TASK_UTILS
from dort_plugin.utils.jit import njit


@TASK_UTILS.register_module()
class ConstantVelocityKalman:
    """Kalman filter with a white-noise-acceleration constant-velocity model.

    Every noise may be one number or a (C,) array per class (indexed by the tracks' labels).

    Args:
        accel_std: process noise, standard deviation of the acceleration (m/s^2).
        pos_std: measurement noise of the detected centre (m).
        vel_std: measurement noise of the detected velocity (m/s).
        init_vel_std: extra velocity uncertainty of a new track on top of ``vel_std`` (m/s).
        pos_rel_std: extra centre noise per metre of distance from the ego (m/m): a camera's
            depth error grows with the distance; the noise of a detection at range ``r`` is
            ``pos_std + pos_rel_std * r``.
    """

    def __init__(self, accel_std=3.0, pos_std=0.5, vel_std=1.0, init_vel_std=2.0,
                 pos_rel_std=0.0):
        values = dict(accel_std=accel_std, pos_std=pos_std, vel_std=vel_std,
                      init_vel_std=init_vel_std, pos_rel_std=pos_rel_std)
        for key, value in values.items():
            value = np.asarray(value, dtype=np.float64)
            finite = value[np.isfinite(value)]  # NaN marks an untracked class
            if np.any(finite < 0) or np.isinf(value).any():
                raise ValueError(f"tracker config 'motion.{key}' must be finite and >= 0, "
                                 f"got {values[key]}")
            setattr(self, key, value)
        if np.any(np.asarray(pos_std) == 0) and np.all(np.asarray(pos_rel_std) == 0):
            raise ValueError("tracker config 'motion.pos_std' must be > 0 (the measurement noise "
                             "of a detected centre); got 0")

    @staticmethod
    def _var(std: np.ndarray, labels: np.ndarray):
        """Per-track variances (N,) of per-class standard deviations, or one float for all."""
        return std[labels] ** 2 if std.ndim else float(std) ** 2

    def position_var(self, measurements: np.ndarray, labels: np.ndarray,
                     sigmas: np.ndarray | None = None) -> np.ndarray:
        """Measurement variance (N,) of each detection's centre, per axis.

        Args:
            measurements: (N, 4) ``[x, y, vx, vy]`` in the ego's reference frame.
            labels: (N,) class indices.
            sigmas: optional (N,) predicted standard deviation of the centre (m), e.g. DORT's
                refined-box uncertainty; it replaces the range model where given (finite).
        """
        rel = self.pos_rel_std[labels] if self.pos_rel_std.ndim else self.pos_rel_std
        std = (self.pos_std[labels] if self.pos_std.ndim else self.pos_std) + \
            rel * np.sqrt(measurements[:, 0] ** 2 + measurements[:, 1] ** 2)
        if sigmas is not None:
            std = np.where(np.isfinite(sigmas), sigmas, std)
        var = std * std
        return var if np.ndim(var) else np.full(len(measurements), var)

    def initiate(self, measurements: np.ndarray, labels: np.ndarray, pos_var=None):
        """New tracks from detections.

        Args:
            measurements: (N, 4) ``[x, y, vx, vy]``.
            labels: (N,) class indices.
            pos_var: (N,) centre measurement variance (default :meth:`position_var`).

        Returns:
            state (N, 4) and per-axis covariance (N, 2, 2) of ``(position, velocity)``.
        """
        cov = np.zeros((len(labels), 2, 2))
        cov[:, 0, 0] = self.position_var(measurements, labels) if pos_var is None else pos_var
        cov[:, 1, 1] = self._var(self.vel_std, labels) + self._var(self.init_vel_std, labels)
        return measurements.astype(np.float64, copy=True), cov

    def predict(self, state: np.ndarray, cov: np.ndarray, labels: np.ndarray, dt: float):
        """Propagate (N, 4) states and (N, 2, 2) covariances by ``dt`` seconds."""
        return _predict(np.ascontiguousarray(state, dtype=np.float64), np.ascontiguousarray(cov, dtype=np.float64),
                        np.asarray(labels, dtype=np.int64), float(dt), self._table(self.accel_std))

    @staticmethod
    def change_frame(state: np.ndarray, cov: np.ndarray, a2b: np.ndarray):
        """Express states of frame ``a`` in frame ``b`` (4x4 ``a2b``, BEV part).

        The covariance is rotation-invariant (see the module doc) and is returned as is.
        """
        # Positions rotate and shift, velocities only rotate: one (4, 4) product for both.
        m = np.zeros((4, 4))
        m[:2, :2] = m[2:, 2:] = a2b[:2, :2].T
        new_state = state @ m
        new_state[:, :2] += a2b[:2, 3]
        return new_state, cov

    def update(self, state: np.ndarray, cov: np.ndarray, measurements: np.ndarray,
               labels: np.ndarray, pos_var=None):
        """Correct (N, 4) states with (N, 4) measurements ``[x, y, vx, vy]``.

        ``pos_var`` (N,) is the centre measurement variance (default :meth:`position_var`).
        """
        r = self.position_var(measurements, labels) if pos_var is None else pos_var
        return _update(np.ascontiguousarray(state, dtype=np.float64), np.ascontiguousarray(cov, dtype=np.float64),
                       np.ascontiguousarray(measurements, dtype=np.float64), np.asarray(labels, dtype=np.int64),
                       np.asarray(r, dtype=np.float64), self._table(self.vel_std))

    @staticmethod
    def _table(std: np.ndarray) -> np.ndarray:
        """A noise as a (C,) per-class table, or (1,) when it is one number for all classes."""
        return std.reshape(-1)


@njit
def _noise(table: np.ndarray, label: int) -> float:
    """The variance of a noise table (see ``_table``) for one class."""
    std = table[0] if len(table) == 1 else table[label]
    return std * std


# The filter's two steps per track as compiled loops over scalars: about 30 array operations per
# step on ~50 tracks would cost more than the rest of a tracker frame.

@njit
def _predict(state, cov, labels, dt, accel_std):
    # x' = x + dt v on both axes; P' = F P F^T + Q with F = [[1, dt], [0, 1]] and the
    # white-noise-acceleration Q = accel_var [[dt^4/4, dt^3/2], [dt^3/2, dt^2]], written out per
    # entry of the symmetric P = [[a, b], [b, c]].
    new_state, new_cov = state.copy(), np.empty_like(cov)
    q2, q3, q4 = dt * dt, dt * dt * dt / 2, dt * dt * dt * dt / 4
    for i in range(len(state)):
        accel_var = _noise(accel_std, labels[i])
        a, b, c = cov[i, 0, 0], cov[i, 0, 1], cov[i, 1, 1]
        new_cov[i, 0, 0] = a + dt * (2.0 * b + dt * c) + accel_var * q4
        new_cov[i, 0, 1] = new_cov[i, 1, 0] = b + dt * c + accel_var * q3
        new_cov[i, 1, 1] = c + accel_var * q2
        new_state[i, 0] += dt * state[i, 2]
        new_state[i, 1] += dt * state[i, 3]
    return new_state, new_cov


@njit
def _update(state, cov, measurements, labels, pos_var, vel_std):
    # P = [[a, b], [b, c]] per track, R = diag(r, q): the 2x2 algebra written out (the covariance
    # stays symmetric).
    new_state, new_cov = np.empty_like(state), np.empty_like(cov)
    for i in range(len(state)):
        a, b, c = cov[i, 0, 0], cov[i, 0, 1], cov[i, 1, 1]
        r, q = pos_var[i], _noise(vel_std, labels[i])
        sa, sc = a + r, c + q                                   # innovation covariance S = P + R
        inv_det = 1.0 / (sa * sc - b * b)
        k00, k01 = (a * sc - b * b) * inv_det, b * r * inv_det  # gain P S^-1
        k10, k11 = b * q * inv_det, (c * sa - b * b) * inv_det
        for axis in range(2):
            d_pos = measurements[i, axis] - state[i, axis]
            d_vel = measurements[i, 2 + axis] - state[i, 2 + axis]
            new_state[i, axis] = state[i, axis] + k00 * d_pos + k01 * d_vel
            new_state[i, 2 + axis] = state[i, 2 + axis] + k10 * d_pos + k11 * d_vel
        new_cov[i, 0, 0] = a - k00 * a - k01 * b                 # (I - K) P
        new_cov[i, 0, 1] = new_cov[i, 1, 0] = b - k00 * b - k01 * c
        new_cov[i, 1, 1] = c - k10 * b - k11 * c
    return new_state, new_cov
