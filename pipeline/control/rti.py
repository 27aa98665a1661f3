"""Real-time iteration (RTI) of the nMPC: one Gauss–Newton SQP step per control step.

The NLP of :class:`~pipeline.control.nmpc_problem.NmpcProblem` is a sum of squared weighted residuals
R(w, p) (Eq. 6.30 / 6.48) under the multiple-shooting equalities (Eq. 6.41–6.42) and bounds.
At the warm start w̄ (the previous solution shifted by one stage) the step solves the QP

    min ½ Δwᵀ (J_Rᵀ J_R) Δw + (J_Rᵀ R)ᵀ Δw   s.t.  lbg ≤ g(w̄) + J_g Δw ≤ ubg,  lbx ≤ w̄ + Δw ≤ ubx

(Gauss–Newton Hessian: positive semi-definite without second derivatives of the dynamics) and
returns w̄ + Δw.  Tracking the slowly moving references of a 20 Hz loop, one such step per
control period follows the converged solution closely after a few steps (Diehl et al.'s
real-time iteration); ``iterations`` > 1 runs more full SQP steps.  The linearisation is one
CasADi function, the QP a CasADi ``conic`` (sparse active-set ``qrqp`` by default).
"""

from __future__ import annotations

from typing import Dict, Optional

import casadi as ca
import numpy as np

__all__ = ["RtiSolver", "QP_SOLVERS"]

QP_SOLVERS = ("qrqp", "osqp", "daqp", "proxqp", "hpipm")


class RtiSolver:
    """Gauss–Newton SQP steps on an :class:`NmpcProblem`'s NLP; :meth:`solve` like the problem's."""

    def __init__(
        self,
        problem,
        qpsol: str = "hpipm",
        iterations: int = 1,
        jit: bool = False,
        cold_iterations: int = 5,
        cold_tol: float = 1e-6,
    ) -> None:
        if qpsol not in QP_SOLVERS:
            raise ValueError(f"unknown QP solver {qpsol!r}, expected one of {QP_SOLVERS}")
        self.problem = problem
        self.iterations = max(1, int(iterations))
        self.cold_iterations = max(self.iterations, int(cold_iterations))
        self.cold_tol = float(cold_tol)
        w, p, g = problem.nlp["x"], problem.nlp["p"], problem.nlp["g"]
        r = problem.residuals
        jr = ca.jacobian(r, w)
        jg = ca.jacobian(g, w)
        h = ca.mtimes(jr.T, jr)
        grad = ca.mtimes(jr.T, r)
        opts: Dict = {}
        if jit:
            opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"]}})
        # the QP's bounds relative to w are computed here too: every argument of the QP call is
        # then already a CasADi matrix (converting numpy vectors costs more than the QP's setup)
        lbx, ubx = ca.SX.sym("lbx", w.numel()), ca.SX.sym("ubx", w.numel())
        lbg, ubg = ca.SX.sym("lbg", g.numel()), ca.SX.sym("ubg", g.numel())
        self.linearise = ca.Function(
            "rti_lin",
            [w, p, lbx, ubx, lbg, ubg],
            [h]
            + [ca.densify(e) for e in (grad,)]
            + [jg]
            + [ca.densify(e) for e in (lbg - g, ubg - g, lbx - w, ubx - w)],
            ["w", "p", "lbx_abs", "ubx_abs", "lbg", "ubg"],
            ["h", "g", "a", "lba", "uba", "lbx", "ubx"],
            opts,
        )

        # warm start: the previous solution shifted by one stage inside CasADi (Python's
        # conversion of a vector costs more than the shift), then linearised, in one call
        n, nx, stride = problem.N, problem.nx, problem.nx + 2
        w_prev, s0 = ca.SX.sym("w_prev", w.numel()), p[:nx]
        st = [w_prev[k * stride : k * stride + nx] for k in range(1, n + 1)] + [
            w_prev[n * stride :]
        ]
        ac = [w_prev[k * stride + nx : (k + 1) * stride] for k in range(1, n)] + [
            w_prev[(n - 1) * stride + nx : n * stride]
        ]
        off = s0[:3] - st[0][:3]
        st = [s0] + [ca.vertcat(x[:3] + off, x[3:]) for x in st[1:]]
        w0 = ca.vertcat(*[e for k in range(n) for e in (st[k], ac[k])], st[n])
        lin_w0 = self.linearise(w0, p, lbx, ubx, lbg, ubg)
        self.linearise_shifted = ca.Function(
            "rti_lin_shifted",
            [w_prev, p, lbx, ubx, lbg, ubg],
            list(lin_w0) + [w0],
            ["w_prev", "p", "lbx_abs", "ubx_abs", "lbg", "ubg"],
            ["h", "g", "a", "lba", "uba", "lbx", "ubx", "w0"],
            opts,
        )
        self._last: Optional[tuple] = None  # (numpy solution returned, its CasADi copy)
        qp_opts: Dict = {"error_on_fail": False}
        if qpsol == "hpipm":  # the stage structure: [gap_k, stage-k constraints] row blocks
            n, nx, nu = problem.N, problem.nx, 2
            ng_k = nu if problem.jerk else 0
            qp_opts.update(
                {
                    "N": n,
                    "nx": [nx] * (n + 1),
                    "nu": [nu] * n + [0],
                    "ng": [nx + ng_k] + [ng_k] * (n - 1) + [0],
                    "hpipm": {"mode": "speed_abs", "iter_max": 60},
                }
            )
        elif qpsol == "qrqp":
            qp_opts.update({"print_iter": False, "print_header": False, "print_info": False})
        elif qpsol == "osqp":
            qp_opts["osqp"] = {
                "verbose": False,
                "eps_abs": 1e-8,
                "eps_rel": 1e-8,
                "polish": True,
                "max_iter": 4000,
            }
        self.qp = ca.conic(
            "rti_qp",
            qpsol,
            {"h": ca.Sparsity(h.sparsity()), "a": ca.Sparsity(jg.sparsity())},
            qp_opts,
        )
        self.qpsol = qpsol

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
        """``iterations`` SQP steps from ``guess``, or from ``warm_from`` (a previous solution)
        shifted by :meth:`NmpcProblem.shift`'s rule; without either (cold start) up to
        ``cold_iterations`` until the step is below ``cold_tol``.  The problem's result dict."""
        pr = self.problem
        state0 = np.asarray(state0, dtype=float).ravel()
        ref = np.asarray(ref, dtype=float).ravel()
        if ref.size != pr._n_ref:
            raise ValueError(f"ref has {ref.size} values, expected {pr._n_ref}")
        p = ca.DM(np.concatenate([state0, [float(theta_ref)], ref, np.asarray(weights, float)]))
        shifted = None
        if warm_from is not None:
            if self._last is not None and warm_from is self._last[0]:
                shifted = self._last[1]
            else:
                guess = pr.shift(warm_from, state0)
        cold = guess is None and shifted is None
        w = (
            None
            if shifted is not None
            else ca.DM(np.asarray(guess if guess is not None else pr.initial_guess(state0), float))
        )
        bounds = pr._bounds()  # CasADi copies of the problem's bounds, made once
        if direction:
            lbx, ubx = (ca.DM(b) for b in pr.travel_bounds(state0, direction))
        else:
            lbx, ubx = bounds["lbx"], bounds["ubx"]
        ok, status, done = True, "rti", 0
        for _ in range(self.cold_iterations if cold else self.iterations):
            if w is None:
                if shifted is None:  # unreachable: w starts None only from a shifted solution
                    raise RuntimeError("RTI: no iterate")
                qp_in = self.linearise_shifted(
                    w_prev=shifted,
                    p=p,
                    lbx_abs=lbx,
                    ubx_abs=ubx,
                    lbg=bounds["lbg"],
                    ubg=bounds["ubg"],
                )
                w = qp_in.pop("w0")
            else:
                qp_in = self.linearise(
                    w=w, p=p, lbx_abs=lbx, ubx_abs=ubx, lbg=bounds["lbg"], ubg=bounds["ubg"]
                )
            dw = self.qp(**qp_in)["x"]
            stats = self.qp.stats()
            ok = bool(stats["success"])
            if not ok:
                status = str(stats.get("return_status", "qp failed"))
                break
            w = w + dw
            done += 1
            if cold and float(ca.mmax(ca.fabs(dw))) < self.cold_tol:
                break
        w_dm = w if w is not None else shifted
        if w_dm is None:  # unreachable: without a shifted solution the iterate starts at a guess
            raise RuntimeError("RTI: no iterate")
        w = w_dm.full().ravel()
        self._last = (w, w_dm) if ok else None
        states, accels = pr.unpack(w)
        inputs = states[:-1, 3:5] + pr.dt * accels
        return {
            "w": w,
            "states": states,
            "accels": accels,
            "inputs": inputs,
            "success": ok and bool(np.all(np.isfinite(w))),
            "status": status,
            "iterations": done,
        }
