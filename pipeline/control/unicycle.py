"""Ideal unicycle (thesis Eq. 3.2 / 6.23) for tests, figures and the MPC prediction models.

    ẋ = v cos θ,   ẏ = v sin θ,   θ̇ = ω                                   (Eq. 6.23)

Discretised with explicit Euler (Eq. 6.25) or classical Runge–Kutta 4 (Eq. 6.26–6.27).  The
numpy functions here are the reference the CasADi prediction models in ``nmpc.py`` are tested
against.  Input noise is uniform ±``fraction`` of the limits (thesis §6.2.1: 5 %), state
(measurement) noise Gaussian N(0, (0.03, 0.03, 0.04)); both take an explicit
``numpy.random.Generator``: there is no global RNG.
"""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

import numpy as np

from pipeline.types import RobotLimits

__all__ = [
    "unicycle_rhs",
    "step_euler",
    "step_rk4",
    "step",
    "input_noise",
    "state_noise",
    "UnicycleSim",
]

INTEGRATORS = ("euler", "rk4")


def unicycle_rhs(pose: np.ndarray, v: float, omega: float) -> np.ndarray:
    """Right-hand side of Eq. 6.23 for a pose (x, y, θ)."""
    return np.array([v * np.cos(pose[2]), v * np.sin(pose[2]), omega])


def step_euler(pose, v: float, omega: float, dt: float) -> np.ndarray:
    """One explicit Euler step (Eq. 6.25)."""
    pose = np.asarray(pose, dtype=float)
    return pose + dt * unicycle_rhs(pose, v, omega)


def step_rk4(pose, v: float, omega: float, dt: float) -> np.ndarray:
    """One RK4 step (Eq. 6.26–6.27) with the input held constant over the step (zero-order hold)."""
    pose = np.asarray(pose, dtype=float)
    k1 = unicycle_rhs(pose, v, omega)
    k2 = unicycle_rhs(pose + 0.5 * dt * k1, v, omega)
    k3 = unicycle_rhs(pose + 0.5 * dt * k2, v, omega)
    k4 = unicycle_rhs(pose + dt * k3, v, omega)
    return pose + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def step(pose, v: float, omega: float, dt: float, integrator: str = "rk4") -> np.ndarray:
    """One step with the named integrator ("euler" | "rk4")."""
    if integrator == "euler":
        return step_euler(pose, v, omega, dt)
    if integrator == "rk4":
        return step_rk4(pose, v, omega, dt)
    raise ValueError(f"unknown integrator {integrator!r}; expected one of {INTEGRATORS}")


def input_noise(
    rng: np.random.Generator, limits: RobotLimits = RobotLimits(), fraction: float = 0.05
) -> Tuple[float, float]:
    """Uniform motor noise of amplitude ``fraction`` × speed limits (thesis §6.2.1, 5 %)."""
    dv = fraction * limits.v_max_mps
    dw = fraction * limits.omega_max_radps
    return float(rng.uniform(-dv, dv)), float(rng.uniform(-dw, dw))


def state_noise(
    rng: np.random.Generator, sigma: Sequence[float] = (0.03, 0.03, 0.04)
) -> np.ndarray:
    """Gaussian pose-estimate noise (thesis §6.2.1: σ = 0.03 m, 0.03 m, 0.04 rad)."""
    return rng.normal(0.0, np.asarray(sigma, dtype=float))


class UnicycleSim:
    """A minimal ideal unicycle: holds the true pose, applies commands, optionally noisy.

    ``input_noise_fraction`` > 0 adds uniform motor noise (Eq. not numbered, §6.2.1) to each applied
    command; ``state_noise_sigma`` (if given) makes :meth:`measured_pose` noisy.  ``substeps``
    integrates a control period with several smaller steps.
    """

    def __init__(
        self,
        pose=(0.0, 0.0, 0.0),
        dt_s: float = 0.05,
        integrator: str = "rk4",
        substeps: int = 1,
        rng: Optional[np.random.Generator] = None,
        input_noise_fraction: float = 0.0,
        state_noise_sigma: Optional[Sequence[float]] = None,
        limits: RobotLimits = RobotLimits(),
    ) -> None:
        self.pose = np.array(pose, dtype=float)
        self.twist = np.zeros(2)
        self.t_s = 0.0
        self.dt_s = float(dt_s)
        self.integrator = integrator
        self.substeps = int(substeps)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.input_noise_fraction = float(input_noise_fraction)
        self.state_noise_sigma = state_noise_sigma
        self.limits = limits

    def measured_pose(self) -> np.ndarray:
        if self.state_noise_sigma is None:
            return self.pose.copy()
        return self.pose + state_noise(self.rng, self.state_noise_sigma)

    def apply(self, v_mps: float, omega_radps: float) -> np.ndarray:
        """Apply (v, ω) for one control period; return the new true pose."""
        v, w = float(v_mps), float(omega_radps)
        if self.input_noise_fraction > 0.0:
            nv, nw = input_noise(self.rng, self.limits, self.input_noise_fraction)
            v, w = v + nv, w + nw
        h = self.dt_s / self.substeps
        for _ in range(self.substeps):
            self.pose = step(self.pose, v, w, h, self.integrator)
        self.twist = np.array([v, w])
        self.t_s += self.dt_s
        return self.pose.copy()
