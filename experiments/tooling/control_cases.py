"""Deterministic benchmark cases of the low-level controllers, for ``qolo bench``.

Each case is a controller configuration driven in closed loop on the ideal unicycle by a
deterministic moving-attractor DS (:func:`~pipeline.control.closed_loop.moving_attractor_ds`) for
``n_steps`` control periods; the per-solve time is the controller's own ``Command.solve_ms``
(solver plus guard).  The thesis-like configuration (IPOPT, no warm start, N = 15) is in the same
list (``thesis_baseline_*``) so results can be reported as ratios within one process.

    from experiments.tooling.control_cases import CASES, run_case
    result = run_case(CASES["nmpc_velocity_N20"])          # dict: median_ms, p99_ms, failures …
    fn = make_callable("nmpc_velocity_N20"); fn()          # zero-argument callable
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Callable, Dict, List, Optional

import numpy as np

from pipeline.control.closed_loop import moving_attractor_ds, run_closed_loop
from pipeline.control.config import ControlConfig
from pipeline.control.factory import make_controller

__all__ = ["BenchCase", "CASES", "run_case", "make_callable", "run_all"]


@dataclass(frozen=True)
class BenchCase:
    name: str
    config: ControlConfig
    n_steps: int = 600
    start: tuple = (0.0, -0.5, 0.0)


def _cases() -> Dict[str, BenchCase]:
    out: Dict[str, BenchCase] = {}

    def add(name: str, **kw) -> None:
        out[name] = BenchCase(name, ControlConfig(**kw))

    for n in (7, 15, 20, 40):
        add(f"nmpc_velocity_N{n}", controller="nmpc_velocity", horizon=n)
        add(f"nmpc_position_N{n}", controller="nmpc_position", horizon=n)
    for n in (10, 20, 40):
        add(f"bounded_mpc_N{n}", controller="bounded_mpc", horizon=n)
    add("nmpc_velocity_N20_euler", controller="nmpc_velocity", horizon=20, integrator="euler")
    add("nmpc_velocity_N20_ipopt_warm", controller="nmpc_velocity", horizon=20, solver="ipopt")
    # JIT-compiled NLP functions (build 2–7 s, once): opt-in, not run by the tests
    add("nmpc_velocity_N20_jit", controller="nmpc_velocity", horizon=20, jit=True)
    add("nmpc_position_N20_jit", controller="nmpc_position", horizon=20, jit=True)
    add("stabilized_feedback", controller="stabilized_feedback")
    add("flatness", controller="flatness")
    # thesis-like: IPOPT (exact Hessian), cold start, N = 15 (§6.5.1 Test 4)
    add("thesis_baseline_nmpc_velocity_N15", controller="nmpc_velocity", horizon=15,
        solver="ipopt", warm_start=False, max_iter=3000, deadline_ms=1e9)
    add("thesis_baseline_nmpc_position_N15", controller="nmpc_position", horizon=15,
        solver="ipopt", warm_start=False, max_iter=3000, deadline_ms=1e9)
    return out


CASES: Dict[str, BenchCase] = _cases()


class _CpuTimed:
    """Proxy recording the thread CPU time of every ``step`` (immune to preemption by other
    processes, unlike the wall-clock ``solve_ms`` on a shared machine)."""

    def __init__(self, controller) -> None:
        self.controller = controller
        self.cpu_ms: List[float] = []

    def reset(self) -> None:
        self.controller.reset()

    def step(self, state, plan, t_s):
        t0 = time.thread_time()
        cmd = self.controller.step(state, plan, t_s)
        self.cpu_ms.append((time.thread_time() - t0) * 1000.0)
        return cmd


def run_case(case: BenchCase, n_steps: Optional[int] = None) -> Dict[str, float]:
    """Build the controller, run the closed loop, return timing and failure statistics.

    ``median_ms``/``p99_ms``/``max_ms``: wall clock per step (``Command.solve_ms``);
    ``cpu_median_ms``/``cpu_p99_ms``: thread CPU time per step.
    """
    t0 = time.perf_counter()
    ctl = _CpuTimed(make_controller(case.config))
    build_s = time.perf_counter() - t0
    n = int(n_steps or case.n_steps)
    log = run_closed_loop(ctl, moving_attractor_ds(), start=case.start,
                          duration_s=n * case.config.dt_s, dt_s=case.config.dt_s)
    ms = np.asarray(log["solve_ms"], dtype=float)
    cpu = np.asarray(ctl.cpu_ms, dtype=float)
    not_ok = log["status"] != "ok"
    return {
        "name": case.name,
        "controller": case.config.controller,
        "solver": case.config.solver,
        "horizon": case.config.horizon,
        "warm_start": case.config.warm_start,
        "n": int(ms.size),
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "cpu_median_ms": float(np.median(cpu)),
        "cpu_p99_ms": float(np.percentile(cpu, 99)),
        "failures": int(not_ok.sum()),
        "failure_rate": float(not_ok.mean()),
        "build_s": build_s,
    }


def make_callable(name: str, n_steps: Optional[int] = None) -> Callable[[], Dict[str, float]]:
    """A zero-argument callable running the named case."""
    case = CASES[name]
    return lambda: run_case(case, n_steps)


def run_all(names: Optional[List[str]] = None, n_steps: Optional[int] = None,
            deadline_ms: Optional[float] = None) -> List[Dict[str, float]]:
    """Run several cases in this process (``deadline_ms`` overrides every case's deadline)."""
    rows = []
    for name in names or list(CASES):
        case = CASES[name]
        if deadline_ms is not None:
            case = replace(case, config=replace(case.config, deadline_ms=deadline_ms))
        rows.append(run_case(case, n_steps))
    return rows
