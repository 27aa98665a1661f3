"""The nMPC problem of the unicycle: the NLP of position control (§6.4) and velocity control (§6.5).

Transcription (multiple shooting, built once with CasADi ``nlpsol``):

* stage state ``s_k = (x, y, θ, v_{k-1}, ω_{k-1})`` — the previous command is part of the state —
  and stage input ``a_k = (lin_acc, ang_acc)``; the command of interval k is
  ``u_k = (v, ω)_k = s_k[3:5] + h·a_k`` and the pose follows Eq. 6.23 discretised with Euler
  (Eq. 6.25) or RK4 (Eq. 6.26–6.27) under zero-order hold of ``u_k``;
* with the previous command in the state, the rate limits of Eq. 6.37–6.38 (|U_k − U_{k−1}| ≤ h·acc)
  become plain bounds on ``a_k`` and the speed limits of Eq. 6.36 bounds on ``s_{k+1}[3:5]``: every
  constraint is single-stage, which is what fatrop's structure detection needs;
* ``s_0 = (ξ_0, U_prev)`` is an equality constraint (Eq. 6.41) placed after the stage-0 gap
  (fatrop's ordering ``[gap0 lincon0 gap1 …]``), the dynamics are equalities (Eq. 6.42);
* jerk limits (Eq. 6.34, 6.39–6.40; Table 6.1: 0.1 m/s³, 0.05 rad/s³) are optional
  (``jerk_limits``, off by default): the state then also carries the previous acceleration and
  |a_k − a_{k−1}| ≤ h·jerk (≡ |U_{k+1} − 2U_k + U_{k−1}| ≤ h²·jerk) is a single-stage inequality.
  ``jerk_scope = "applied"`` also limits a_0 against the acceleration of the last two issued
  commands (the applied commands then respect the jerk limit); ``"plan"`` is Eq. 6.39 / 6.58
  literally: U_1 − 2U_0 + U_prev involves no command before U_prev, so a_0 is free and the jerk
  limit shapes the plan only.
  (Eq. 6.40 in the thesis has ``u_{k−1}`` where U_{i−1} is meant; we implement the intended
  second difference.)  At 20 Hz these limits allow Δa ≤ 0.005 m/s² per step: the robot barely
  moves in 25 s (the thesis reports that in §6.4 Test 3) and a state the previous acceleration
  cannot brake from in time is infeasible (the guard then falls back) — with
  ``jerk_scope = "applied"``; the thesis's own form (``"plan"``, the default) leaves the applied
  commands' jerk free, which is how its robot reached the goal with these limits (§6.5.1 Test 1).

Costs:

* position (Eq. 6.30, G_x = Q·Q with Q = diag(10, 10, 0.1), G_u = R·R with R = 0 (Eq. 6.44–6.45)):
  Σ_{k=0}^{N} (X_k − X_ref,k)ᵀ G_x (X_k − X_ref,k) + Σ_{k=0}^{N−1} u_kᵀ G_u u_k;
* velocity (Eq. 6.48, G_θ = q_θ², G_V = q_V², G_u = R·R (Eq. 6.62–6.65)):
  Σ_{k=0}^{N} G_θ (θ_k − θ_ref)²
  + Σ_{k=0}^{N−1} G_Vx (v_k cos θ_k − V_x)² + G_Vy (v_k sin θ_k − V_y)²
  + u_kᵀ G_u u_k;
* both plus ``accel_weight``·‖a_k‖² (not in the thesis; smooths the commands under noise,
  see :class:`~pipeline.control.config.NmpcVelocityConfig`).

The heading references are unwrapped to within π of the current heading before they enter the
quadratic cost (the thesis's plain difference makes the robot spin a full turn at the ±π seam).

Warm start: the whole previous primal solution (all stage states and inputs) shifted by one stage,
the last stage repeated, stage 0 replaced by the measured state.  All weights and references are
parameters, so one build serves both gain sets and every heading method.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import casadi as ca
import numpy as np

from pipeline.control.codegen import compiled_solver
from pipeline.types import RobotLimits

__all__ = ["NmpcProblem", "discrete_dynamics", "NX", "NU"]

_LOG = logging.getLogger(__name__)

NX = 5  # x, y, θ, v_prev, ω_prev
NU = 2  # lin_acc, ang_acc


def discrete_dynamics(dt: float, integrator: str, jerk: bool = False) -> ca.Function:
    """F(s_k, a_k) -> s_{k+1} for the augmented stage state (Eq. 6.23 + 6.25 / 6.26–6.27).

    With ``jerk`` the state also carries the previous acceleration (7 states)."""
    s = ca.SX.sym("s", NX + (NU if jerk else 0))
    a = ca.SX.sym("a", NU)
    u = s[3:5] + dt * a

    def rhs(pose):
        return ca.vertcat(u[0] * ca.cos(pose[2]), u[0] * ca.sin(pose[2]), u[1])

    pose = s[0:3]
    if integrator == "euler":
        nxt = pose + dt * rhs(pose)
    elif integrator == "rk4":
        k1 = rhs(pose)
        k2 = rhs(pose + 0.5 * dt * k1)
        k3 = rhs(pose + 0.5 * dt * k2)
        k4 = rhs(pose + dt * k3)
        nxt = pose + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    else:
        raise ValueError(f"unknown integrator {integrator!r}")
    out = ca.vertcat(nxt, u, a) if jerk else ca.vertcat(nxt, u)
    return ca.Function("F", [s, a], [out], ["s", "a"], ["s_next"])


class NmpcProblem:
    """The nMPC NLP of kind "velocity" or "position", built once; :meth:`solve` with named inputs.

    Parameters (named, see :meth:`solve`): ``state0`` (x, y, θ, v_prev, ω_prev), ``theta_ref``,
    ``v_ref`` (velocity form) or ``p_ref`` (N+1 × 2, position form), ``weights``.
    Outputs: ``states`` (N+1 × 5), ``accels`` (N × 2), ``inputs`` (N × 2: the commands u_k),
    ``success``, ``status``, ``iterations``.

    The solver's work is bounded by ``max_iter``; IPOPT additionally gets ``max_wall_time`` =
    ``time_limit_s`` (fatrop 1.1.8 has no wall-time option).

    ``codegen`` evaluates the NLP functions from C compiled once per machine and cached
    (:mod:`pipeline.control.codegen`; :attr:`library` is its path, None when the build is not
    possible and the in-memory functions are used); ``jit`` compiles them in this process instead.
    Neither applies to the RTI's own functions except through ``jit``.
    """

    def __init__(
        self,
        kind: str,
        horizon: int,
        dt_s: float,
        integrator: str = "rk4",
        solver: str = "fatrop",
        limits: RobotLimits = RobotLimits(),
        max_iter: int = 100,
        tol: float = 1e-6,
        jit: bool = False,
        accel_weight: float = 0.1,
        jerk_limits: bool = False,
        time_limit_s: Optional[float] = None,
        jerk_scope: str = "plan",
        qpsol: str = "hpipm",
        rti_iterations: int = 1,
        codegen: bool = False,
    ) -> None:
        if kind not in ("velocity", "position"):
            raise ValueError(f"unknown nMPC kind {kind!r}")
        # Baked into the NLP: a NaN weight would make every solve iterate to max_iter or hang.
        if not (0.0 <= accel_weight < float("inf") and 0.0 < dt_s < float("inf")):
            raise ValueError(
                f"nMPC: accel_weight must be finite and >= 0 and dt_s finite and > 0, got "
                f"{accel_weight}, {dt_s}"
            )
        if not (1 <= int(horizon) and 1 <= int(max_iter) and 0.0 < tol < float("inf")):
            raise ValueError("nMPC: need horizon >= 1, max_iter >= 1, 0 < tol < inf")
        self.kind, self.N, self.dt, self.solver_name = kind, int(horizon), float(dt_s), solver
        self.limits = limits
        self.jerk = bool(jerk_limits)
        if jerk_scope not in ("applied", "plan"):
            raise ValueError(f"unknown jerk_scope {jerk_scope!r}")
        # "plan" is Eq. 6.58–6.59 literally: the first planned step is limited against U_prev
        # only, so the jerk shapes the plan but not the sequence of applied commands
        self.jerk_applied = self.jerk and jerk_scope == "applied"
        self.nx = nx = NX + (NU if self.jerk else 0)
        N, dt = self.N, self.dt
        t0 = time.perf_counter()
        F = discrete_dynamics(dt, integrator, self.jerk)

        S = [ca.SX.sym(f"s{k}", nx) for k in range(N + 1)]
        A = [ca.SX.sym(f"a{k}", NU) for k in range(N)]
        s0 = ca.SX.sym("state0", nx)
        theta_ref = ca.SX.sym("theta_ref")
        weights = ca.SX.sym("weights", 5)
        if kind == "velocity":
            ref = ca.SX.sym("v_ref", 2)
        else:
            ref = ca.SX.sym("p_ref", 2 * (N + 1))
        p = ca.vertcat(s0, theta_ref, ref, weights)
        self._n_ref = int(ref.numel())

        J: Any = 0  # the cost, a CasADi SX expression
        R = []  # the same cost as weighted residuals, J = ‖R‖² (Gauss–Newton form for the RTI)
        sw = ca.sqrt(weights)
        sa = float(np.sqrt(accel_weight))
        for k in range(N + 1):
            th = S[k][2]
            if kind == "velocity":
                J += weights[0] * (th - theta_ref) ** 2
                R.append(sw[0] * (th - theta_ref))
            else:
                J += weights[0] * (S[k][0] - ref[2 * k]) ** 2
                J += weights[1] * (S[k][1] - ref[2 * k + 1]) ** 2
                J += weights[2] * (th - theta_ref) ** 2
                R += [
                    sw[0] * (S[k][0] - ref[2 * k]),
                    sw[1] * (S[k][1] - ref[2 * k + 1]),
                    sw[2] * (th - theta_ref),
                ]
            if k < N:
                u = S[k][3:5] + dt * A[k]
                if kind == "velocity":
                    J += weights[1] * (u[0] * ca.cos(th) - ref[0]) ** 2
                    J += weights[2] * (u[0] * ca.sin(th) - ref[1]) ** 2
                    R += [
                        sw[1] * (u[0] * ca.cos(th) - ref[0]),
                        sw[2] * (u[0] * ca.sin(th) - ref[1]),
                    ]
                J += weights[3] * u[0] ** 2 + weights[4] * u[1] ** 2
                J += accel_weight * ca.sumsqr(A[k])
                R += [sw[3] * u[0], sw[4] * u[1], sa * A[k][0], sa * A[k][1]]
        self.residuals = ca.vertcat(*R)

        w, g, eq, lbg, ubg = [], [], [], [], []
        hj = dt * np.array([limits.jerk_max_mps3, limits.ang_jerk_max_radps3])
        for k in range(N):
            w += [S[k], A[k]]
            g.append(S[k + 1] - F(S[k], A[k]))  # gap_k (Eq. 6.42), fatrop form x_{k+1} - F
            eq += [True] * nx
            lbg += [0.0] * nx
            ubg += [0.0] * nx
            if k == 0:
                g.append(S[0] - s0)  # Eq. 6.41 (with U_prev, Eq. 6.37)
                eq += [True] * nx
                lbg += [0.0] * nx
                ubg += [0.0] * nx
            if self.jerk:  # Eq. 6.39–6.40: |a_k − a_{k−1}| ≤ h·jerk (= |ΔΔU| ≤ h²·jerk)
                g.append(A[k] - S[k][NX:])
                eq += [False] * NU
                free = k == 0 and not self.jerk_applied
                lbg += [-np.inf] * NU if free else list(-hj)
                ubg += [np.inf] * NU if free else list(hj)
        w.append(S[N])
        self._w = ca.vertcat(*w)
        nlp: Dict[str, Any] = {"x": self._w, "p": p, "f": J, "g": ca.vertcat(*g)}
        self.nlp = nlp
        self.n_w = int(self._w.numel())
        self.n_g = int(nlp["g"].numel())

        opts: Dict = {"print_time": False, "error_on_fail": False}
        jit_opts = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"]}}
        if solver == "fatrop":
            opts.update(
                {
                    "structure_detection": "auto",
                    "equality": eq,
                    "fatrop": {"print_level": -1, "max_iter": int(max_iter), "tol": float(tol)},
                }
            )
        elif solver == "rti":
            pass
        elif solver == "ipopt":
            opts["ipopt"] = {
                "print_level": 0,
                "sb": "yes",
                "max_iter": int(max_iter),
                "tol": float(tol),
            }
            if time_limit_s is not None and 0.0 < time_limit_s < 1e6:
                opts["ipopt"]["max_wall_time"] = float(time_limit_s)
        else:
            raise ValueError(f"unknown solver {solver!r}")
        self.rti = None
        self.solver = None
        #: the machine-cached library the NLP functions are evaluated from (None: in memory)
        self.library: Optional[Path] = None
        if solver != "rti":
            name = f"nmpc_{kind}"
            expanded = dict(opts, expand=True)
            if codegen:  # the in-memory solver (0.1 s) supplies the functions to generate
                in_memory = ca.nlpsol(name, solver, nlp, expanded)
                self.solver, self.library = compiled_solver(in_memory, solver, opts)
            if self.solver is None or (jit and self.library is None):
                self.solver = ca.nlpsol(
                    name, solver, nlp, dict(expanded, **jit_opts) if jit else expanded
                )

        # bounds: stage 0 free (fixed by the equality), speeds on s_1..s_N, accelerations on a_k
        lbx = np.full(self.n_w, -np.inf)
        ubx = np.full(self.n_w, np.inf)
        for k in range(N + 1):
            i = k * (nx + NU)
            if k >= 1:
                lbx[i + 3], ubx[i + 3] = limits.v_min_mps, limits.v_max_mps
                lbx[i + 4], ubx[i + 4] = -limits.omega_max_radps, limits.omega_max_radps
            if k < N:
                lbx[i + nx], ubx[i + nx] = -limits.accel_max_mps2, limits.accel_max_mps2
                lbx[i + nx + 1] = -limits.ang_accel_max_radps2
                ubx[i + nx + 1] = limits.ang_accel_max_radps2
        self.lbx, self.ubx = lbx, ubx
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        if solver == "rti":
            from pipeline.control.rti import RtiSolver

            self.rti = RtiSolver(self, qpsol, rti_iterations, jit)
        self.build_s = time.perf_counter() - t0
        _LOG.debug("built %s nMPC N=%d with %s in %.2f s", kind, N, solver, self.build_s)

    def as_function(self) -> ca.Function:
        """The solver as a CasADi Function with named inputs and outputs.

        Inputs ``state0, theta_ref, ref, weights, guess``; outputs ``inputs`` (2 × N commands),
        ``states`` (nx × N+1), ``accels`` (2 × N).  For code generation or embedding in a larger
        CasADi graph; the Python API (:meth:`solve`) adds status and warm-start handling.
        """
        if self.solver is None:
            raise ValueError("as_function needs an NLP solver (fatrop or ipopt), not the RTI")
        nx, N = self.nx, self.N
        s0 = ca.MX.sym("state0", nx)
        th = ca.MX.sym("theta_ref")
        ref = ca.MX.sym("ref", self._n_ref)
        wts = ca.MX.sym("weights", 5)
        guess = ca.MX.sym("guess", self.n_w)
        sol = self.solver(
            x0=guess,
            p=ca.vertcat(s0, th, ref, wts),
            lbx=self.lbx,
            ubx=self.ubx,
            lbg=self.lbg,
            ubg=self.ubg,
        )
        stride = nx + NU
        w = sol["x"]
        states = ca.horzcat(*[w[k * stride : k * stride + nx] for k in range(N + 1)])
        accels = ca.horzcat(*[w[k * stride + nx : (k + 1) * stride] for k in range(N)])
        inputs = states[3:5, :N] + self.dt * accels
        return ca.Function(
            f"nmpc_{self.kind}_N{N}",
            [s0, th, ref, wts, guess],
            [inputs, states, accels],
            ["state0", "theta_ref", "ref", "weights", "guess"],
            ["inputs", "states", "accels"],
        )

    # ------------------------------------------------------------------ layout helpers
    def pack(self, states: np.ndarray, accels: np.ndarray) -> np.ndarray:
        """Stage-wise decision vector from (N+1 × 5) states and (N × 2) accelerations."""
        w = np.empty(self.n_w)
        nx, N = self.nx, self.N
        stride = nx + NU
        body = w[: N * stride].reshape(N, stride)
        body[:, :nx] = states[:N]
        body[:, nx:] = accels[:N]
        w[N * stride :] = states[N]
        return w

    def unpack(self, w: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        nx, N = self.nx, self.N
        stride = nx + NU
        w = np.asarray(w, dtype=float).ravel()
        body = w[: N * stride].reshape(N, stride)
        states = np.empty((N + 1, nx))
        states[:N] = body[:, :nx]
        states[N] = w[N * stride : N * stride + nx]
        return states, body[:, nx:].copy()

    def initial_guess(self, state0: np.ndarray) -> np.ndarray:
        """Cold start: hold the previous command, roll the unicycle out, zero accelerations."""
        states = np.zeros((self.N + 1, self.nx))
        states[0] = state0
        v, w = state0[3], state0[4]
        for k in range(self.N):
            x, y, th = states[k, :3]
            states[k + 1, :5] = (
                x + self.dt * v * np.cos(th),
                y + self.dt * v * np.sin(th),
                th + self.dt * w,
                v,
                w,
            )
        return self.pack(states, np.zeros((self.N, NU)))

    def shift(self, w_prev: np.ndarray, state0: np.ndarray) -> np.ndarray:
        """Warm start: shift all stages (states and inputs) by one, repeat the last, set stage 0."""
        states, accels = self.unpack(w_prev)
        states = np.vstack([states[1:], states[-1:]])
        accels = np.vstack([accels[1:], accels[-1:]])
        # keep the guess consistent with the measured stage 0 (translation/rotation offset)
        offset = state0[:3] - states[0, :3]
        states[:, :3] += offset
        states[0] = state0
        return self.pack(states, accels)

    def travel_bounds(self, state0: np.ndarray, direction: int) -> Tuple[np.ndarray, np.ndarray]:
        """Speed bounds restricted to one direction of travel (+1 forward, −1 backward, 0 free).

        Stage k's speed may still have the other sign while the robot brakes from ``v_prev`` at
        the fastest feasible rate (the acceleration limit, and with jerk limits the acceleration
        ramp from the previous acceleration), so the restriction never makes the problem
        infeasible; from then on |v| keeps the chosen sign.
        """
        lbx, ubx = self.lbx.copy(), self.ubx.copy()
        if direction == 0:
            return lbx, ubx
        lim, h, stride = self.limits, self.dt, self.nx + NU
        a_max = lim.accel_max_mps2
        ramp = np.full(self.N, a_max)
        if self.jerk_applied:  # |a_k − a_{k−1}| ≤ h·jerk: the braking acceleration builds up
            a_prev = float(state0[NX]) * direction
            ramp = np.minimum(a_max, a_prev + h * lim.jerk_max_mps3 * np.arange(1, self.N + 1))
        # fastest change of v towards the chosen sign: v_prev + h·Σ ramp (Eq. 6.37 discretised)
        reach = direction * float(state0[3]) + h * np.cumsum(ramp)
        idx = np.arange(1, self.N + 1) * stride + 3
        if direction > 0:
            lbx[idx] = np.maximum(lim.v_min_mps, np.minimum(0.0, reach))
        else:
            ubx[idx] = np.minimum(lim.v_max_mps, np.maximum(0.0, -reach))
        return lbx, ubx

    # ------------------------------------------------------------------ solve
    def _bounds(self) -> Dict:
        """The bounds as CasADi DMs, converted once (again if an array is replaced)."""
        arrays = (self.lbx, self.ubx, self.lbg, self.ubg)
        cache = getattr(self, "_bounds_cache", None)
        if cache is None or any(a is not b for a, b in zip(cache[0], arrays)):
            dms = dict(zip(("lbx", "ubx", "lbg", "ubg"), (ca.DM(a) for a in arrays)))
            cache = (arrays, dms)
            self._bounds_cache = cache
        return cache[1]

    def solve(
        self,
        state0,
        theta_ref: float,
        ref,
        weights,
        guess: Optional[np.ndarray] = None,
        direction: int = 0,
        warm_from: Optional[np.ndarray] = None,
    ) -> Dict:
        """Solve once. ``ref`` is ``v_ref`` (2,) or ``p_ref`` (N+1, 2) depending on the kind;
        ``direction`` restricts the direction of travel (:meth:`travel_bounds`); ``warm_from`` (a
        previous solution ``w``) warm-starts from it shifted by one stage (:meth:`shift`)."""
        state0 = np.asarray(state0, dtype=float).ravel()
        ref = np.asarray(ref, dtype=float).ravel()
        if ref.size != self._n_ref:
            raise ValueError(f"ref has {ref.size} values, expected {self._n_ref}")
        p = np.concatenate([state0, [float(theta_ref)], ref, np.asarray(weights, float)])
        if not np.isfinite(p).all():
            # A NaN/inf parameter can keep the solver iterating without ever converging (a hang
            # at step 0 with fatrop): refuse it; the guard then falls back or brakes.
            raise ValueError(
                "nMPC: non-finite solver input (state, heading reference, reference or weights)"
            )
        if self.rti is not None:
            return self.rti.solve(state0, theta_ref, ref, weights, guess, direction, warm_from)
        if warm_from is not None:  # before x0: the shifted previous solution is the initial guess
            guess = self.shift(warm_from, state0)
        x0 = guess if guess is not None else self.initial_guess(state0)
        if direction:
            lbx, ubx = self.travel_bounds(state0, direction)
            bounds = dict(self._bounds(), lbx=lbx, ubx=ubx)
        else:
            bounds = self._bounds()
        solver = self.solver
        if solver is None:  # unreachable: without an NLP solver the RTI solved above
            raise RuntimeError("nMPC: no NLP solver")
        sol = solver(x0=x0, p=p, **bounds)
        stats = solver.stats()
        w = np.asarray(sol["x"]).ravel()
        states, accels = self.unpack(w)
        inputs = states[:-1, 3:5] + self.dt * accels
        return {
            "w": w,
            "states": states,
            "accels": accels,
            "inputs": inputs,
            "success": bool(stats.get("success", False)),
            "status": str(stats.get("return_status", "")),
            "iterations": int(stats.get("iter_count", -1)),
        }
