"""The fault injector: the episode hook that applies a scenario's ``[faults]`` every control step.

Before the policy (``on_observation``) every fault whose window is open and whose ``probability``
draw hits edits the observation through its own ``apply()`` (``experiments.faults``), in
configuration order; compute faults arm the stack's controller or a stage proxy.  After the
policy (``on_decision``) the injector counts the status of the command and of perception at
the steps a fault hit; ``summary()`` is ``metrics.json["faults"]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from experiments.faults import (
    COMPUTE_KINDS,
    FaultsConfig,
    FaultWindow,
    StageExceptionFault,
)
from experiments.schema import ScenarioError
from pipeline.types import Scan

__all__ = ["FaultInjector", "FaultState"]


def _finite(x: float) -> bool:
    return math.isfinite(x)


# ---------------------------------------------------------------------------------- stage proxy
class _FaultyStage:
    """Wraps a stack stage (perception, planner, controller): remembers its last output and raises
    when armed.  Every other attribute is the wrapped stage's."""

    def __init__(self, inner: Any, name: str) -> None:
        self._inner = inner
        self._name = name
        self.armed = 0
        self.last: Any = None

    def __getattr__(self, item: str) -> Any:
        return getattr(self._inner, item)

    def step(self, *args: Any, **kwargs: Any) -> Any:
        if self.armed > 0:
            self.armed -= 1
            raise RuntimeError(f"injected {self._name} exception")
        out = self._inner.step(*args, **kwargs)
        self.last = out
        return out


def _wrap_stage(stack: Any, attr: str) -> _FaultyStage:
    cur = getattr(stack, attr)
    if isinstance(cur, _FaultyStage):
        return cur
    proxy = _FaultyStage(cur, attr)
    setattr(stack, attr, proxy)
    return proxy


@dataclass
class FaultState:
    """Per-episode state of one configured fault: its windows, hits and what it froze or drew."""

    kind: str
    cfg: FaultWindow
    window: int = -1
    windows: int = 0
    hits: int = 0
    offset: Optional[np.ndarray] = None
    frozen: Optional[Tuple[Scan, ...]] = None


class FaultInjector:
    """The episode hook that applies the configured faults (deterministic given its ``rng``)."""

    def __init__(self, config: FaultsConfig, rng: np.random.Generator, stack: Any = None,
                 source: str = "<memory>") -> None:
        self.config = config
        self.rng = rng
        self.states = [FaultState(kind, cfg) for kind, cfg in config.faults]
        self.stack = stack
        self._perception: Optional[_FaultyStage] = None
        self.stage_proxies: Dict[str, _FaultyStage] = {}
        self._pending: List[str] = []  # kinds hit at this step (outcome counted after the policy)
        self.outcome: Dict[str, Dict[str, int]] = {}
        self.perception_outcome: Dict[str, Dict[str, int]] = {}
        self.nonfinite_commands = 0
        self._truth: Any = None  # the ground truth of the previous step (missed_target)
        kinds = {k for k, _ in config.faults}
        needs_stack = kinds & {*COMPUTE_KINDS, "missed_target"}
        if self.stack is None:
            if needs_stack:
                raise ScenarioError(
                    f"{source}: faults.{sorted(needs_stack)[0]}: needs the pipeline stack policy")
            return
        self._perception = _wrap_stage(self.stack, "perception")
        ctrl = self.stack.controller
        if "solver" in kinds or "deadline_overrun" in kinds:
            if not all(hasattr(ctrl, m) for m in ("inject_failure", "inject_nan", "inject_delay",
                                                  "inject_exception")):
                k = "solver" if "solver" in kinds else "deadline_overrun"
                raise ScenarioError(
                    f"{source}: faults.{k}: the configured controller "
                    f"({type(ctrl).__name__}) has no fault-injection hooks"
                )
        for _, cfg in config.faults:
            if isinstance(cfg, StageExceptionFault):
                if cfg.stage == "control":
                    # The policy's guarded controller is what the stack's control stage calls.
                    proxy = _wrap_stage(self.stack.policy, "controller")
                    self.stack.controller = proxy
                else:
                    attr = {"perception": "perception", "planning": "planner"}[cfg.stage]
                    proxy = _wrap_stage(self.stack, attr)
                self.stage_proxies[cfg.stage] = proxy
        if "perception" in self.stage_proxies:
            self._perception = self.stage_proxies["perception"]

    def target_estimate(self, t_s: float) -> Optional[np.ndarray]:
        """The target's position now: the ground truth of the previous step moved on at its
        velocity (the *real* person), else the perception stage's last estimate."""
        tgt = self._truth.target() if self._truth is not None else None
        if tgt is not None:
            dt = t_s - float(tgt.t_s) if _finite(t_s) and _finite(float(tgt.t_s)) else 0.0
            p = np.asarray(tgt.position, float) + np.asarray(tgt.velocity, float) * max(dt, 0.0)
            if np.all(np.isfinite(p)):
                return p
        last = self._perception.last if self._perception is not None else None
        tgt = last.target if last is not None else None  # a PerceptionOutput
        if tgt is None:
            return None
        p = np.asarray(tgt.position, float)
        return p if np.all(np.isfinite(p)) else None

    # ------------------------------------------------------------------ episode hook
    def on_observation(self, obs: Any) -> Any:
        """The observation with every fault that hits this step applied, in configuration order."""
        hit_kinds: List[str] = []
        for st in self.states:
            w = st.cfg.window_index(obs.t_s)
            if w < 0:
                st.window = -1
                continue
            if w != st.window:  # a new window opens
                st.window = w
                st.windows += 1
                st.frozen = None
                st.offset = None
            if not (st.cfg.probability >= 1.0 or self.rng.random() < st.cfg.probability):
                continue
            st.hits += 1
            hit_kinds.append(st.kind)
            obs = st.cfg.apply(st, obs, self)
        self._pending = hit_kinds
        return obs

    def on_decision(self, obs: Any, decision: Any) -> None:
        """Count the status of the command (and of perception) at the steps a fault hit."""
        self._truth = obs.ground_truth
        pending, self._pending = self._pending, []
        if not pending or self.stack is None:
            return
        cmd = decision.command
        status = cmd.status.value
        if not (math.isfinite(cmd.v_mps) and math.isfinite(cmd.omega_radps)):
            self.nonfinite_commands += 1
        last = self._perception.last if self._perception is not None else None
        pstatus = last.status if last is not None else "n/a"
        for kind in pending:
            d = self.outcome.setdefault(kind, {})
            d[status] = d.get(status, 0) + 1
            p = self.perception_outcome.setdefault(kind, {})
            p[pstatus] = p.get(pstatus, 0) + 1

    def on_step(self, record: Any) -> None:
        """Nothing after the step: the outcome was counted in ``on_decision``."""

    # ------------------------------------------------------------------ report
    def summary(self) -> Dict[str, Any]:
        """Per kind: windows, injected steps, command/perception status at those steps."""
        kinds = sorted({st.kind for st in self.states})
        injected = {k: sum(st.hits for st in self.states if st.kind == k) for k in kinds}
        windows = {k: sum(st.windows for st in self.states if st.kind == k) for k in kinds}
        stack_counts = dict(self.stack.fault_counts) if self.stack is not None else {}
        return {
            "kinds": kinds,
            "injected_steps": injected,
            "windows": windows,
            "command_status": {k: dict(self.outcome.get(k, {})) for k in kinds},
            "perception_status": {k: dict(self.perception_outcome.get(k, {})) for k in kinds},
            "stack_fault_counts": stack_counts,
            "nonfinite_commands": self.nonfinite_commands,
        }
