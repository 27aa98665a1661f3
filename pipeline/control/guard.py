"""Real-time guard shared by every controller: a command within its deadline, or a fallback.

:class:`GuardedController` owns everything that is not the control law itself:

* the previous command ``U_prev`` (Eq. 6.37): the controllers rate-limit against the last command
  they *issued*, not the measured twist (which is noisy); after :meth:`reset` the first step uses
  the measured twist, clipped to the limits;
* validation of the inputs (non-finite state or DS velocity → fallback);
* the deadline: a result whose compute time exceeds ``deadline_ms`` is discarded (the solver
  cannot be pre-empted, its work is bounded by ``max_iter``) — the robot then uses what it would
  have used had the controller not answered in time.  The compute time is modelled by default
  (``deadline_clock = "model"``: ``model_solve_ms`` plus any injected delay, so the outcome does not
  depend on the machine or its load); ``"wall"`` judges the measured time (real-time emulation);
* the fallback: the previous plan shifted by one step (status FALLBACK) while it lasts, otherwise
  a bounded brake at the acceleration limits (``Command.brake``, status BRAKE);
* the final safety net: every command is clipped to the Table 6.1 speed limits and to the
  acceleration limits relative to the previous command, and is finite;
* fault injection (config :class:`~pipeline.control.config.FaultInjection` or the ``inject_*``
  methods) for robustness tests.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, Deque, Optional, Tuple

import numpy as np

from pipeline.control.config import ControlConfig
from pipeline.types import (
    Command,
    CommandStatus,
    PlannerOutput,
    RobotLimits,
    RobotState,
    clip_scalar,
)

__all__ = ["RawSolution", "GuardedController", "rate_limit"]

_LOG = logging.getLogger(__name__)


@dataclass
class RawSolution:
    """What a control law returns before the guard: the command and its plan, if any."""

    ok: bool
    v_mps: float
    omega_radps: float
    horizon_states: Optional[np.ndarray] = None
    horizon_inputs: Optional[np.ndarray] = None
    message: str = ""


def rate_limit(
    v: float, w: float, prev: Tuple[float, float], dt_s: float, limits: RobotLimits
) -> Tuple[float, float]:
    """Clip (v, ω) to the speed limits and |u − u_prev| ≤ dt·acc (Eq. 6.33 / 6.37); NaN → prev."""
    pv, pw = limits.clip(*prev)
    v = float(v) if np.isfinite(v) else pv
    w = float(w) if np.isfinite(w) else pw
    dv = limits.accel_max_mps2 * dt_s
    dw = limits.ang_accel_max_radps2 * dt_s
    v = float(clip_scalar(v, max(limits.v_min_mps, pv - dv), min(limits.v_max_mps, pv + dv)))
    w = float(
        clip_scalar(w, max(-limits.omega_max_radps, pw - dw), min(limits.omega_max_radps, pw + dw))
    )
    return v, w


#: (state, v, ω) → the (v, ω) to command instead.
CommandFilter = Callable[[RobotState, float, float], Tuple[float, float]]


class GuardedController:
    """Base class: subclasses implement :meth:`_solve` (and optionally the reset/failure hooks)."""

    name = "guarded"

    def __init__(self, config: ControlConfig) -> None:
        self.config = config
        self.limits = config.limits
        self.dt_s = config.dt_s
        self._pending: Deque[Tuple[str, float]] = deque()
        #: Optional safety filter on a successful solve's (v, ω), applied before the rate limits
        #: (a policy's speed governor, :mod:`pipeline.policy.governor`).
        self.command_filter: Optional[CommandFilter] = None
        self.reset()

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget the previous command, the previous plan and the warm start."""
        self._prev: Optional[Tuple[float, float]] = None
        self._plan_states: Optional[np.ndarray] = None
        self._plan_inputs: Optional[np.ndarray] = None
        self._plan_age = 0
        self._step_index = 0
        self._pending.clear()
        self._warned = False  # the solve-exception warning is logged once per episode
        self._reset_impl()

    def inject_failure(self, count: int = 1) -> None:
        """The next ``count`` solves are reported as failed."""
        self._pending.extend([("fail", 0.0)] * count)

    def inject_nan(self, count: int = 1) -> None:
        """The next ``count`` solutions are replaced by NaN."""
        self._pending.extend([("nan", 0.0)] * count)

    def inject_delay(self, delay_ms: float, count: int = 1) -> None:
        """The next ``count`` solves take ``delay_ms`` longer (modelled, or slept with "wall")."""
        self._pending.extend([("delay", float(delay_ms))] * count)

    def inject_exception(self, count: int = 1) -> None:
        """The next ``count`` solves raise."""
        self._pending.extend([("raise", 0.0)] * count)

    @property
    def previous_command(self) -> Optional[Tuple[float, float]]:
        return self._prev

    def step(self, state: RobotState, plan: PlannerOutput, t_s: float) -> Command:
        """One control step: a finite, bounded :class:`Command` in time, or a fallback."""
        t0 = time.perf_counter()
        prev = self._prev if self._prev is not None else self.limits.clip(*state.twist)
        fault, delay_ms = self._fault_for_step()
        wall = self.config.deadline_clock == "wall"
        raw: Optional[RawSolution] = None
        reason = ""
        try:
            if not (np.isfinite(state.pose).all() and np.isfinite(plan.xi_dot).all()):
                reason = "non-finite state or DS velocity"
            elif fault == "raise":
                raise RuntimeError("injected exception")
            else:
                raw = self._solve(state, plan, t_s, prev)
                if fault == "delay" and wall:
                    time.sleep(delay_ms / 1000.0)
                if fault == "fail":
                    raw.ok = False
                    raw.message = "injected solver failure"
                elif fault == "nan":
                    raw.v_mps = float("nan")
                    raw.message = "injected NaN"
        except Exception as exc:  # noqa: BLE001 - a controller must never crash the loop
            reason = f"exception: {exc}"
            if not self._warned:  # once per episode (reset), then debug
                self._warned = True
                _LOG.warning(
                    "%s: solve raised %r (further ones logged at debug level)", self.name, exc
                )
            else:
                _LOG.debug("%s: solve raised %r", self.name, exc)
            raw = None
        elapsed_ms = (time.perf_counter() - t0) * 1000.0
        judged_ms = (
            elapsed_ms
            if wall
            else self.config.model_solve_ms + (delay_ms if fault == "delay" else 0.0)
        )
        self._step_index += 1

        if raw is not None and not reason:
            finite = np.isfinite(raw.v_mps) and np.isfinite(raw.omega_radps)
            if raw.horizon_inputs is not None and not np.isfinite(raw.horizon_inputs).all():
                finite = False
            if not raw.ok:
                reason = f"solver failure: {raw.message}" if raw.message else "solver failure"
            elif not finite:
                reason = f"non-finite solution {raw.message}".strip()
            elif judged_ms > self.config.deadline_ms:
                reason = (
                    f"overrun: {judged_ms:.2f} ms ({self.config.deadline_clock}) > "
                    f"deadline {self.config.deadline_ms:.2f} ms"
                )
        if not reason and raw is not None:  # (raw is None only with a reason)
            v, w = raw.v_mps, raw.omega_radps
            if self.command_filter is not None:
                v, w = self.command_filter(state, v, w)
            v, w = rate_limit(v, w, prev, self.dt_s, self.limits)
            self._plan_states = raw.horizon_states
            self._plan_inputs = raw.horizon_inputs
            self._plan_age = 0
            self._prev = (v, w)
            total_ms = (time.perf_counter() - t0) * 1000.0
            return Command(
                v_mps=v,
                omega_radps=w,
                status=CommandStatus.OK,
                horizon_states=raw.horizon_states,
                horizon_inputs=raw.horizon_inputs,
                solve_ms=total_ms,
                message=raw.message,
                judged_ms=judged_ms,
            )
        self._on_failure()
        cmd = self._fallback(prev, reason)
        self._prev = (cmd.v_mps, cmd.omega_radps)
        total_ms = (time.perf_counter() - t0) * 1000.0
        return Command(
            v_mps=cmd.v_mps,
            omega_radps=cmd.omega_radps,
            status=cmd.status,
            horizon_states=cmd.horizon_states,
            horizon_inputs=cmd.horizon_inputs,
            solve_ms=total_ms,
            message=cmd.message,
            judged_ms=judged_ms,
        )

    # ------------------------------------------------------------------ internals
    def _fault_for_step(self) -> Tuple[str, float]:
        if self._pending:
            return self._pending.popleft()
        f = self.config.faults
        i = self._step_index
        if i in f.raise_steps:
            return "raise", 0.0
        if i in f.fail_steps:
            return "fail", 0.0
        if i in f.nan_steps:
            return "nan", 0.0
        if i in f.delay_steps:
            return "delay", f.delay_ms
        return "", 0.0

    def _fallback(self, prev: Tuple[float, float], reason: str) -> Command:
        """Shifted previous plan while it lasts, else a bounded brake."""
        inputs, states = self._plan_inputs, self._plan_states
        age = self._plan_age + 1
        if inputs is not None and age < inputs.shape[0]:
            self._plan_age = age
            v, w = rate_limit(inputs[age, 0], inputs[age, 1], prev, self.dt_s, self.limits)
            hs = states[age:] if states is not None and age < states.shape[0] else None
            _LOG.info("%s: fallback to shifted plan (age %d): %s", self.name, age, reason)
            return Command(
                v_mps=v,
                omega_radps=w,
                status=CommandStatus.FALLBACK,
                horizon_states=hs,
                horizon_inputs=inputs[age:],
                message=f"{reason}; shifted previous plan (age {age})",
            )
        self._plan_inputs = None
        self._plan_states = None
        _LOG.info("%s: brake: %s", self.name, reason)
        return Command.brake(
            prev[0],
            prev[1],
            dt_s=self.dt_s,
            limits=self.limits,
            message=f"{reason}; no previous plan left, bounded brake",
        )

    def _reset_impl(self) -> None:
        """Subclass hook: forget warm starts."""

    def _on_failure(self) -> None:
        """Subclass hook: called when a solve is discarded (e.g. drop the warm start)."""

    def _solve(
        self, state: RobotState, plan: PlannerOutput, t_s: float, prev: Tuple[float, float]
    ) -> RawSolution:
        raise NotImplementedError
