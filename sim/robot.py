"""Qolo's differential drive: (v, ω) commands to wheel servos, and the robot's ground-truth state.

Thesis Eq. 3.2: v = r(ω_R + ω_L)/2, ω = r(ω_R − ω_L)/b.  Commands are clipped to the speed limits
and rate-limited at the acceleration limits (Table 6.1), as on the real robot; optional input
noise (thesis ch. 6: uniform ±5 % of the limits) is added after the rate limiter.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from pipeline.types import QOLO_FOOTPRINT, RobotState, clip_scalar
from sim import constants as C
from sim.config import NoiseConfig, RobotSpec

__all__ = [
    "DiffDrive",
    "wheel_speeds",
    "unicycle_from_wheels",
    "yaw_from_quat",
    "footprint_segment",
]


def wheel_speeds(v_mps: float, omega_radps: float) -> tuple:
    """(ω_L, ω_R) in rad/s for a unicycle command (inverse of Eq. 3.2)."""
    half = 0.5 * C.TRACK_M * omega_radps
    return (v_mps - half) / C.WHEEL_RADIUS_M, (v_mps + half) / C.WHEEL_RADIUS_M


def unicycle_from_wheels(omega_l: float, omega_r: float) -> tuple:
    """(v, ω) from wheel speeds (Eq. 3.2)."""
    r = C.WHEEL_RADIUS_M
    return 0.5 * r * (omega_r + omega_l), r * (omega_r - omega_l) / C.TRACK_M


def footprint_segment(pose) -> np.ndarray:
    """The footprint capsule's axis in the world, rows (front, rear) (2, 2), for a pose (x, y, θ)
    (:data:`pipeline.types.QOLO_FOOTPRINT`, whose radius is ``constants.FOOTPRINT_RADIUS_M``);
    metrics and crowd models use this one definition of Qolo's outline."""
    return QOLO_FOOTPRINT.segment(pose)


def yaw_from_quat(q: np.ndarray) -> float:
    """Yaw (rad) of a MuJoCo (w, x, y, z) quaternion."""
    w, x, y, z = q
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


@dataclass
class _DriveState:
    v_cmd: float = 0.0
    w_cmd: float = 0.0
    v_applied: float = 0.0
    w_applied: float = 0.0


class DiffDrive:
    """Applies unicycle commands to the two wheel velocity servos of one MuJoCo model."""

    def __init__(self, model: mujoco.MjModel, spec: RobotSpec, noise: NoiseConfig) -> None:
        self.spec = spec
        self.noise = noise
        self._act_l = model.actuator(C.LEFT_ACTUATOR).id
        self._act_r = model.actuator(C.RIGHT_ACTUATOR).id
        self._qpos_adr = model.joint(C.ROOT_JOINT).qposadr[0]
        self._qvel_adr = model.joint(C.ROOT_JOINT).dofadr[0]
        self._s = _DriveState()
        self._noise_v = 0.0
        self._noise_w = 0.0

    def reset(self) -> None:
        self._s = _DriveState()
        self._noise_v = self._noise_w = 0.0

    def set_command(self, v_mps: float, omega_radps: float, rng: np.random.Generator) -> None:
        """Set the commanded (v, ω), held until the next call (control rate).

        NaN/inf never reach the motors: they are replaced by 0 (a stop) here too, as a last line
        of defence behind the pipeline's own guards.
        """
        v = float(v_mps) if np.isfinite(v_mps) else 0.0
        w = float(omega_radps) if np.isfinite(omega_radps) else 0.0
        self._s.v_cmd = float(np.clip(v, self.spec.v_min_mps, self.spec.v_max_mps))
        self._s.w_cmd = float(np.clip(w, -self.spec.omega_max_radps, self.spec.omega_max_radps))
        f = self.noise.input_frac
        if f > 0:
            self._noise_v = float(rng.uniform(-f, f) * self.spec.v_max_mps)
            self._noise_w = float(rng.uniform(-f, f) * self.spec.omega_max_radps)

    @property
    def applied(self) -> tuple:
        """The rate-limited (v, ω) currently sent to the wheels (before input noise)."""
        return self._s.v_applied, self._s.w_applied

    @property
    def commanded(self) -> tuple:
        return self._s.v_cmd, self._s.w_cmd

    def update(self, data: mujoco.MjData, dt_s: float) -> None:
        """Advance the rate limiter by ``dt_s`` and write the wheel servo targets."""
        s = self._s
        if self.spec.rate_limit:
            dv = self.spec.accel_max_mps2 * dt_s
            dw = self.spec.ang_accel_max_radps2 * dt_s
            # clip_scalar: np.clip's result for one float, without the array round trip (this
            # runs at every drive step)
            s.v_applied += float(clip_scalar(s.v_cmd - s.v_applied, -dv, dv))
            s.w_applied += float(clip_scalar(s.w_cmd - s.w_applied, -dw, dw))
        else:
            s.v_applied, s.w_applied = s.v_cmd, s.w_cmd
        wl, wr = wheel_speeds(s.v_applied + self._noise_v, s.w_applied + self._noise_w)
        data.ctrl[self._act_l] = wl
        data.ctrl[self._act_r] = wr

    def state(self, data: mujoco.MjData) -> RobotState:
        """Ground-truth pose (x, y, θ) and body-frame twist (v, ω) of ``base_link``."""
        q = data.qpos[self._qpos_adr : self._qpos_adr + 7]
        yaw = yaw_from_quat(q[3:7])
        lin = data.qvel[self._qvel_adr : self._qvel_adr + 3]  # world frame for a free joint
        ang = data.qvel[self._qvel_adr + 3 : self._qvel_adr + 6]  # body frame
        v = float(lin[0] * np.cos(yaw) + lin[1] * np.sin(yaw))
        return RobotState(
            t_s=float(data.time), pose=np.array([q[0], q[1], yaw]), twist=np.array([v, ang[2]])
        )
