"""MPC with input bounding through feedback linearisation of a point P (thesis §6.6, Eq. 6.70–6.79).

1. P = (x + ε cos θ, y + ε sin θ) (Eq. 6.70) is fully actuated: Ṗ = V_P (Eq. 6.71), and
   (v, ω)_ref = T(θ)·V_P with T = [[cos θ, sin θ], [−sin θ / ε, cos θ / ε]] (Eq. 6.72).
2. The reference is tracked by a linear MPC on X = (v, ω), U = (lin_acc, ang_acc):
   X_{k+1} = X_k + h·U_k (Eq. 6.73–6.75), |X_k| ≤ speed limits (6.76), |U_k| ≤ acceleration limits
   (6.77), X_0 = previous command (6.78), cost Σ_{i<N} (X_i − X_ref)ᵀQ(X_i − X_ref)
   + (X_N − X_ref)ᵀQ_N(X_N − X_ref) + Σ U_iᵀ R U_i with Q = Q_N = I, R = 0.1·I (Eq. 6.79).

The QP is condensed (X_k = X_0 + h Σ_{j<k} U_j, decision variables U only: 2N), its Hessian and
constraint matrix are constant, so it is set up once in osqp and only q, l, u change per step;
warm started with the shifted previous solution.  The two channels decouple (block-diagonal).

The decision variables are the body-frame commands themselves, so the rate limits are plain
bounds on U: a known pitfall (rate-limiting world-frame point velocities with
R(θ_k)ᵀ(w_k − w_{k−1}) blocks turning) cannot occur in this formulation.

Where the DS is evaluated (``bounded_mpc.modulate_at``): at the robot centre by default, with
``plan.xi_dot`` used as V_P (an approximation of O(ε)); with ``"look_ahead"`` the stack plans
from P (:func:`~pipeline.control.references.planning_state`), so V_P is the DS modulated at P as in the thesis (§6.6.1
Tests 2 and 4 attribute the near-misses to modulating at P, ε ahead of the centre).
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import osqp
import scipy.sparse as sp

from pipeline.control.config import ControlConfig
from pipeline.control.guard import GuardedController, RawSolution
from pipeline.control.references import point_p

__all__ = [
    "point_p",
    "feedback_linearisation",
    "rollout",
    "BoundedMpcQP",
    "BoundedMpcController",
]


def feedback_linearisation(theta_rad: float, v_p, epsilon_m: float) -> np.ndarray:
    """(v, ω) that move P with velocity V_P (Eq. 6.72)."""
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    vx, vy = float(v_p[0]), float(v_p[1])
    return np.array([c * vx + s * vy, (-s * vx + c * vy) / epsilon_m])


def rollout(pose, inputs: np.ndarray, dt_s: float) -> np.ndarray:
    """Predicted poses for a command sequence (vectorised midpoint-heading Euler, Eq. 6.23)."""
    pose = np.asarray(pose, dtype=float)
    th = pose[2] + dt_s * np.concatenate([[0.0], np.cumsum(inputs[:, 1])])
    th_mid = 0.5 * (th[:-1] + th[1:])
    x = pose[0] + dt_s * np.concatenate([[0.0], np.cumsum(inputs[:, 0] * np.cos(th_mid))])
    y = pose[1] + dt_s * np.concatenate([[0.0], np.cumsum(inputs[:, 0] * np.sin(th_mid))])
    return np.stack([x, y, th], axis=1)


class BoundedMpcQP:
    """The condensed linear MPC of Eq. 6.73–6.79 as one osqp problem, set up once."""

    def __init__(self, horizon: int, dt_s: float, config: ControlConfig) -> None:
        c = config.bounded_mpc
        lim = config.limits
        self.N, self.h = int(horizon), float(dt_s)
        N, h = self.N, self.h
        L = h * np.tril(np.ones((N, N)))  # X_{1..N} = X_0 + L U
        self.L = L
        blocks_P, blocks_A = [], []
        self._lt_w = []
        for q, qn, r in ((c.q_v, c.qn_v, c.r_a), (c.q_omega, c.qn_omega, c.r_alpha)):
            W = np.full(N, q)
            W[-1] = qn
            blocks_P.append(2.0 * (L.T @ (W[:, None] * L) + r * np.eye(N)))
            blocks_A.append(np.vstack([np.eye(N), L]))
            self._lt_w.append(2.0 * (L.T * W[None, :]) @ np.ones(N))  # q = 2 LᵀW1·(X_0 − r)
        self.P = sp.csc_matrix(sp.block_diag(blocks_P))
        self.A = sp.csc_matrix(sp.block_diag(blocks_A))
        self.acc = np.array([lim.accel_max_mps2, lim.ang_accel_max_radps2])
        self.x_lo = np.array([lim.v_min_mps, -lim.omega_max_radps])
        self.x_hi = np.array([lim.v_max_mps, lim.omega_max_radps])
        self.solver = osqp.OSQP()
        q0, l0, u0 = self._vectors(np.zeros(2), np.zeros(2))
        self.solver.setup(
            self.P,
            q0,
            self.A,
            l0,
            u0,
            verbose=False,
            eps_abs=c.eps_abs,
            eps_rel=c.eps_rel,
            max_iter=c.max_iter,
            warm_starting=True,
            polishing=False,
            # A wall-clock limit only in real-time emulation (it makes the result load-dependent);
            # osqp 1.x rejects 0, so "no limit" is 1000 s.
            time_limit=(
                min(float(config.deadline_ms) / 1000.0, 1.0e3)
                if config.deadline_clock == "wall"
                else 1.0e3
            ),
        )

    def _vectors(self, x0: np.ndarray, x_ref: np.ndarray):
        N = self.N
        q, lo, hi = [], [], []
        ones = np.ones(N)
        for ch in range(2):
            q.append(self._lt_w[ch] * (x0[ch] - x_ref[ch]))
            lo.append(np.concatenate([-self.acc[ch] * ones, (self.x_lo[ch] - x0[ch]) * ones]))
            hi.append(np.concatenate([self.acc[ch] * ones, (self.x_hi[ch] - x0[ch]) * ones]))
        return np.concatenate(q), np.concatenate(lo), np.concatenate(hi)

    def solve(self, x0, x_ref, guess: Optional[np.ndarray] = None):
        """Return (ok, status, U (N × 2 accelerations), X (N+1 × 2 velocities))."""
        x0 = np.clip(np.asarray(x0, dtype=float), self.x_lo, self.x_hi)
        q, lo, hi = self._vectors(x0, np.asarray(x_ref, dtype=float))
        self.solver.update(q=q, l=lo, u=hi)
        if guess is not None:
            self.solver.warm_start(x=guess)
        res = self.solver.solve(raise_error=False)
        status = str(res.info.status)
        ok = (
            res.info.status_val
            in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
            and res.x is not None
            and np.all(np.isfinite(res.x))
        )
        z = np.asarray(res.x, dtype=float) if res.x is not None else np.full(2 * self.N, np.nan)
        # ADMM meets the constraints to ~eps only: project onto the exact feasible set (clip the
        # accelerations, integrate with the speed box; a box clip never increases |ΔX|).
        U = np.clip(np.stack([z[: self.N], z[self.N :]], axis=1), -self.acc, self.acc)
        X = np.empty((self.N + 1, 2))
        X[0] = x0
        for k in range(self.N):
            X[k + 1] = np.clip(X[k] + self.h * U[k], self.x_lo, self.x_hi)
        U = np.diff(X, axis=0) / self.h
        return ok, status, U, X, z


class BoundedMpcController(GuardedController):
    """§6.6 controller: feedback-linearised reference, bounded by a linear MPC (osqp)."""

    name = "bounded_mpc"

    def __init__(self, config: ControlConfig) -> None:
        self.qp = BoundedMpcQP(config.horizon, config.dt_s, config)
        self._z_prev: Optional[np.ndarray] = None
        self.last_reference = np.zeros(2)
        super().__init__(config)

    def _reset_impl(self) -> None:
        self._z_prev = None

    def _on_failure(self) -> None:
        self._z_prev = None

    def _solve(self, state, plan, t_s, prev) -> RawSolution:
        eps = self.config.bounded_mpc.epsilon_m
        x_ref = feedback_linearisation(state.pose[2], plan.xi_dot, eps)
        self.last_reference = x_ref
        guess = None
        if self.config.warm_start and self._z_prev is not None:
            N = self.qp.N
            zv, zw = self._z_prev[:N], self._z_prev[N:]
            guess = np.concatenate([zv[1:], zv[-1:], zw[1:], zw[-1:]])
        ok, status, U, X, z = self.qp.solve(np.asarray(prev, float), x_ref, guess)
        if ok:
            self._z_prev = z
        inputs = X[1:]  # the commands of intervals 0..N-1
        return RawSolution(
            ok=ok,
            v_mps=float(inputs[0, 0]),
            omega_radps=float(inputs[0, 1]),
            horizon_states=rollout(state.pose, inputs, self.dt_s),
            horizon_inputs=inputs,
            message="" if ok else status,
        )
