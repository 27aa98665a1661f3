"""Obstacle velocity estimators, vectorised over tracks: finite difference (Eq 7.38), the thesis linear-weight filter (Eq 7.39–7.41) and a constant-velocity Kalman filter."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "VELOCITY_FILTERS",
    "KalmanConfig",
    "finite_difference",
    "linear_weights",
    "linear_weight_velocity",
    "kalman_predict",
    "kalman_update",
    "kalman_init_cov",
]

VELOCITY_FILTERS = ("kalman", "linear_weight", "finite_difference")


def finite_difference(current: np.ndarray, previous: np.ndarray, dt_s) -> np.ndarray:
    """Eq 7.38: ċ(t) = (c(t) − c(t−1)) / dt, row-wise; ``dt_s`` scalar or per row (> 0)."""
    dt = np.maximum(np.asarray(dt_s, float), 1e-6)
    if dt.ndim == 1:
        dt = dt[:, None]
    return (np.asarray(current, float) - np.asarray(previous, float)) / dt


def linear_weights(t_filter: int = 15) -> np.ndarray:
    """Eq 7.41: w = [0, …, 1] (T_filter + 1 entries, oldest first) normalised to sum 1 (Eq 7.40)."""
    w = np.linspace(0.0, 1.0, int(t_filter) + 1)
    return w / w.sum()


def linear_weight_velocity(history: np.ndarray, n_valid: np.ndarray) -> np.ndarray:
    """Eq 7.39 on ``history[N,T+1,2]`` of finite-difference velocities, newest in the last slot.

    Only the newest ``n_valid[i]`` entries of track i are used, with the thesis weights of
    their slots (Eq 7.41) renormalised over them: a young track is not biased towards zero,
    and a full buffer gives exactly Eq 7.39.
    """
    h = np.asarray(history, float)
    n, tp1 = h.shape[0], h.shape[1]
    if n == 0:
        return np.zeros((0, 2))
    nv = np.clip(np.asarray(n_valid, np.int64), 0, tp1)
    slot = np.arange(tp1)[None, :]  # 0 = oldest
    w_full = np.linspace(0.0, 1.0, tp1)[None, :] if tp1 > 1 else np.ones((1, 1))
    w = np.where(slot >= (tp1 - nv)[:, None], w_full, 0.0)
    tot = w.sum(axis=1, keepdims=True)
    w = w / np.where(tot > 0, tot, 1.0)
    return np.einsum("nt,ntk->nk", w, h)


@dataclass(frozen=True)
class KalmanConfig:
    """Constant-velocity Kalman filter, identical and independent for x and y.

    ``accel_sigma_mps2`` is the white-acceleration process noise (people turn and stop:
    ~1 m/s²), ``meas_sigma_m`` the centroid noise of the detector, ``init_vel_sigma_mps`` the
    prior on the velocity of a new track.
    """

    accel_sigma_mps2: float = field(
        default=1.5,
        metadata={
            "doc": "white-acceleration process noise of the constant-velocity Kalman filter (m/s²)",
            "range": "(0, 100]",
        },
    )
    meas_sigma_m: float = field(
        default=0.04,
        metadata={"doc": "standard deviation of a detection's centre (m)", "range": "(0, 10]"},
    )
    init_vel_sigma_mps: float = field(
        default=1.0,
        metadata={
            "doc": "prior standard deviation of a new track's velocity (m/s)",
            "range": "(0, 100]",
        },
    )


def kalman_init_cov(n: int, cfg: KalmanConfig = KalmanConfig()) -> np.ndarray:
    """Initial covariance ``[n,2,2]`` of (position, velocity) along one axis."""
    p = np.zeros((n, 2, 2))
    p[:, 0, 0] = cfg.meas_sigma_m**2
    p[:, 1, 1] = cfg.init_vel_sigma_mps**2
    return p


def kalman_predict(pos, vel, cov, dt_s, cfg: KalmanConfig = KalmanConfig()):
    """Predict ``pos[N,2]``, ``vel[N,2]`` and the per-axis covariance ``cov[N,2,2]`` by ``dt_s``."""
    dt = float(dt_s)
    q = cfg.accel_sigma_mps2**2
    # P ← F P Fᵀ + Q with F = [[1, dt], [0, 1]], Q = q·[[dt⁴/4, dt³/2], [dt³/2, dt²]], elementwise.
    p00, p01, p11 = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    new = np.empty_like(cov)
    new[:, 0, 0] = p00 + 2.0 * dt * p01 + dt * dt * p11 + q * dt**4 / 4.0
    new[:, 0, 1] = new[:, 1, 0] = p01 + dt * p11 + q * dt**3 / 2.0
    new[:, 1, 1] = p11 + q * dt * dt
    return pos + vel * dt, vel.copy(), new


def kalman_update(pos, vel, cov, z, cfg: KalmanConfig = KalmanConfig()):
    """Update tracks with measured positions ``z[N,2]`` (H = [1, 0], R = σ²), vectorised."""
    r = cfg.meas_sigma_m**2
    s = cov[:, 0, 0] + r
    k0 = cov[:, 0, 0] / s
    k1 = cov[:, 1, 0] / s
    innov = z - pos
    pos = pos + k0[:, None] * innov
    vel = vel + k1[:, None] * innov
    p00, p01, p11 = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    new = np.empty_like(cov)
    new[:, 0, 0] = (1 - k0) * p00
    new[:, 0, 1] = (1 - k0) * p01
    new[:, 1, 0] = new[:, 0, 1]
    new[:, 1, 1] = p11 - k1 * p01
    return pos, vel, new
