"""Fault injection for robustness runs: sensor, detector, pose and compute faults.

A scenario's ``[faults]`` table holds one sub-table (or an array of tables) per fault kind.  The
:class:`FaultInjector` is the first hook of every ``experiments.episode.Episode`` of a scenario
with faults: before the policy (``on_observation``) each fault active at that step edits the
observation through its own :meth:`Fault.apply` (scans, people detections, pose estimate) or arms
a compute fault in the stack; after the policy (``on_decision``) the injector counts the status of
the command the faults produced.

Every fault has the same timing parameters (:class:`FaultWindow`): it is *active* in
``[start_s, start_s + duration_s)``, repeated every ``period_s`` seconds when ``period_s > 0``;
while active it hits each control step with ``probability``.  Kinds and their own parameters:

========================  ==================================================================
``lidar_dropout``         beams in ``sectors`` (sensor-frame ``[lo, hi]`` rad; none = the whole
                          sensor) of ``sensors`` (none = all) return nothing (inf); ``remove``
                          drops the whole scan message instead
``nan_ranges``            a ``fraction`` of the beams become ``value``: nan | inf | -inf | mixed
``range_spikes``          a ``fraction`` of the beams jump to a uniform range in [min_m, max_m]
``timestamp_jitter``      N(0, ``std_s``) (clipped to ±``max_s``) on the scan, detection and pose
                          time stamps
``frozen_scan``           the scans of the window's first hit step are repeated unchanged
``false_positives``       a burst of ``count`` fake people detections within ``radius_m`` of
                          the robot
``missed_target``         the target is not seen: people detections and LIDAR returns within
                          ``radius_m`` of the target are removed (its true position, from the
                          ground truth the runner gives the stack; else perception's estimate)
``pose_jump``             the pose estimate jumps by ``jump_m`` (random direction) and
                          ±``jump_rad`` (drawn once per window); ``mode = "nan"`` makes it NaN
``solver``                the controller's solve is reported failed (``kind = "fail"``), returns
                          NaN (``"nan"``) or raises (``"exception"``)
``deadline_overrun``      the solve takes ``delay_ms`` longer (modelled; slept with deadline_clock "wall")
``stage_exception``       the ``stage`` (perception | planning | control) raises inside the stack
========================  ==================================================================

Example::

    [faults.lidar_dropout]
    start_s = 2.0
    duration_s = 1.5
    sectors = [[-0.8, 0.8]]

    [[faults.solver]]
    kind = "fail"
    start_s = 4.0
    duration_s = 1.0
    probability = 0.5

``summary()`` (written to ``metrics.json["faults"]``) counts, per kind, the windows opened and the
steps hit, the status of the command and of perception at those steps, and the stack's own fault
counts.  Compute faults need a policy with a pipeline stack (``experiments.wiring.StackPolicy``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from experiments.schema import CustomTable, ScenarioError, parse_dataclass, to_table
from pipeline.types import PeopleDetections, RobotState, Scan, sensor_world_pose

__all__ = [
    "FAULT_KINDS",
    "FaultWindow",
    "LidarDropoutFault",
    "NanRangesFault",
    "RangeSpikesFault",
    "TimestampJitterFault",
    "FrozenScanFault",
    "FalsePositivesFault",
    "MissedTargetFault",
    "PoseJumpFault",
    "SolverFault",
    "DeadlineOverrunFault",
    "StageExceptionFault",
    "FaultsConfig",
    "FaultInjector",
    "FaultState",
    "parse_faults",
]

_SENSORS = ("front", "rear")


def _need(cond: bool, key: str, allowed: str) -> None:
    if not cond:
        raise ValueError(f"{key}: must be {allowed}")


def _finite(x: float) -> bool:
    return math.isfinite(x)


@dataclass(frozen=True)
class FaultWindow:
    """When a fault is active: ``[start_s, start_s + duration_s)``, every ``period_s`` (0 = once);
    while active each control step is hit with ``probability``."""

    start_s: float = 0.0
    duration_s: float = 1.0e9
    period_s: float = 0.0
    probability: float = 1.0

    def __post_init__(self) -> None:
        _need(_finite(self.start_s) and self.start_s >= 0, "start_s", "a number >= 0 s")
        _need(self.duration_s > 0, "duration_s", "a number > 0 s")
        _need(_finite(self.period_s) and self.period_s >= 0, "period_s",
              "a number >= 0 s (0 = a single window)")
        if self.period_s > 0:
            _need(self.duration_s <= self.period_s, "duration_s", "<= period_s when period_s > 0")
        _need(0.0 <= self.probability <= 1.0, "probability", "in [0, 1]")

    def window_index(self, t_s: float) -> int:
        """Index of the active window at ``t_s`` (-1 when inactive)."""
        if not _finite(t_s):
            return -1
        dt = t_s - self.start_s + 1e-9  # control times are sums of 0.05 s: tolerate round-off
        if dt < 0:
            return -1
        if self.period_s > 0:
            i = int(dt // self.period_s)
            return i if dt - i * self.period_s < self.duration_s else -1
        return 0 if dt < self.duration_s else -1

    def apply(self, st: "FaultState", obs: Any, ctx: "FaultInjector") -> Any:
        """The observation (``experiments.episode.Observation``) with this fault applied, at a
        step it hits; ``st`` is the fault's own per-episode state, ``ctx`` the injector (its
        ``rng``, ``stack``, ``stage_proxies``, ``target_estimate``)."""
        raise NotImplementedError


def _check_sensors(sensors: Sequence[str]) -> None:
    _need(set(sensors) <= set(_SENSORS), "sensors", "a list drawn from 'front', 'rear'")


def _check_fraction(f: float) -> None:
    _need(0.0 < f <= 1.0, "fraction", "in (0, 1]")


@dataclass(frozen=True)
class LidarDropoutFault(FaultWindow):
    sensors: Tuple[str, ...] = ()
    sectors: Tuple[Tuple[float, float], ...] = ()
    remove: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_sensors(self.sensors)
        for lo, hi in self.sectors:
            _need(_finite(lo) and _finite(hi) and lo < hi <= lo + 2 * math.pi, "sectors",
                  "pairs [lo, hi] of angles in rad with lo < hi <= lo + 2π")
        _need(not (self.remove and self.sectors), "remove", "false when sectors are given")

    def apply(self, st: "FaultState", obs: Any, ctx: "FaultInjector") -> Any:
        out = []
        for s in obs.scans:
            if not _sensor_ok(self, s):
                out.append(s)
            elif self.remove:
                continue
            elif not self.sectors:
                out.append(dataclasses.replace(s, ranges_m=np.full(s.n_beams, np.inf)))
            else:
                r = np.array(s.ranges_m, float)
                for lo, hi in self.sectors:
                    span = hi - lo
                    d = np.mod(s.angles_rad - lo, 2 * np.pi)
                    r[d <= span + 1e-12] = np.inf
                out.append(dataclasses.replace(s, ranges_m=r))
        return dataclasses.replace(obs, scans=tuple(out))


@dataclass(frozen=True)
class NanRangesFault(FaultWindow):
    sensors: Tuple[str, ...] = ()
    fraction: float = 0.2
    value: str = "nan"

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_sensors(self.sensors)
        _check_fraction(self.fraction)
        _need(self.value in ("nan", "inf", "-inf", "mixed"), "value",
              "one of 'nan', 'inf', '-inf', 'mixed'")

    def apply(self, st: "FaultState", obs: Any, ctx: "FaultInjector") -> Any:
        rng = ctx.rng

        def corrupt(r: np.ndarray) -> None:
            m = rng.random(r.shape[0]) < self.fraction
            if self.value == "mixed":
                vals = np.array([np.nan, np.inf, -np.inf])[rng.integers(0, 3, r.shape[0])]
                r[m] = vals[m]
            else:
                r[m] = float(self.value)

        return dataclasses.replace(obs, scans=_map_ranges(self, obs.scans, corrupt))


@dataclass(frozen=True)
class RangeSpikesFault(FaultWindow):
    sensors: Tuple[str, ...] = ()
    fraction: float = 0.05
    min_m: float = 0.05
    max_m: float = 0.6

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_sensors(self.sensors)
        _check_fraction(self.fraction)
        _need(_finite(self.min_m) and _finite(self.max_m) and self.min_m <= self.max_m,
              "min_m", "a finite number <= max_m")

    def apply(self, st: "FaultState", obs: Any, ctx: "FaultInjector") -> Any:
        rng = ctx.rng

        def spike(r: np.ndarray) -> None:
            m = rng.random(r.shape[0]) < self.fraction
            r[m] = rng.uniform(self.min_m, self.max_m, int(m.sum()))

        return dataclasses.replace(obs, scans=_map_ranges(self, obs.scans, spike))


@dataclass(frozen=True)
class TimestampJitterFault(FaultWindow):
    std_s: float = 0.05
    max_s: float = 0.5

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(_finite(self.std_s) and self.std_s > 0, "std_s", "a number > 0 s")
        _need(_finite(self.max_s) and self.max_s > 0, "max_s", "a number > 0 s")

    def apply(self, st: "FaultState", obs: Any, ctx: "FaultInjector") -> Any:
        rng = ctx.rng

        def jit(t: float) -> float:
            return float(t + np.clip(rng.normal(0.0, self.std_s), -self.max_s, self.max_s))

        scans = tuple(dataclasses.replace(s, t_s=jit(s.t_s)) for s in obs.scans)
        people = obs.people
        if people is not None:
            people = dataclasses.replace(people, t_s=jit(people.t_s))
        est = obs.estimate
        est = RobotState(t_s=jit(est.t_s), pose=est.pose, twist=est.twist)
        return dataclasses.replace(obs, scans=scans, people=people, estimate=est)


@dataclass(frozen=True)
class FrozenScanFault(FaultWindow):
    sensors: Tuple[str, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_sensors(self.sensors)

    def apply(self, st: "FaultState", obs: Any, ctx: "FaultInjector") -> Any:
        if st.frozen is None:
            st.frozen = obs.scans
            return obs
        frozen = {s.sensor: s for s in st.frozen}
        out = tuple(frozen.get(s.sensor, s) if _sensor_ok(self, s) else s for s in obs.scans)
        return dataclasses.replace(obs, scans=out)


@dataclass(frozen=True)
class FalsePositivesFault(FaultWindow):
    count: int = 10
    radius_m: float = 3.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(1 <= self.count <= 1000, "count", "an integer in [1, 1000]")
        _need(0 < self.radius_m <= 100, "radius_m", "in (0, 100] m")

    def apply(self, st: "FaultState", obs: Any, ctx: "FaultInjector") -> Any:
        rng, people = ctx.rng, obs.people
        c = np.asarray(obs.estimate.pose[:2], float)
        if not np.all(np.isfinite(c)):
            c = np.zeros(2)
        rad = self.radius_m * np.sqrt(rng.random(self.count))
        ang = rng.uniform(-np.pi, np.pi, self.count)
        fake = c + np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
        base = people.positions if people is not None else np.zeros((0, 2))
        conf = people.confidence if people is not None else np.zeros(0)
        people = PeopleDetections(
            t_s=obs.t_s, positions=np.vstack([base, fake]),
            confidence=np.concatenate([conf, rng.uniform(0.3, 1.0, self.count)]), fresh=True,
        )
        return dataclasses.replace(obs, people=people)


@dataclass(frozen=True)
class MissedTargetFault(FaultWindow):
    radius_m: float = 0.7

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(0 < self.radius_m <= 5, "radius_m", "in (0, 5] m")

    def apply(self, st: "FaultState", obs: Any, ctx: "FaultInjector") -> Any:
        tgt = ctx.target_estimate(obs.t_s)
        if tgt is None:
            return obs
        people, est = obs.people, obs.estimate
        if people is not None and len(people):
            keep = np.linalg.norm(people.positions - tgt, axis=1) > self.radius_m
            people = PeopleDetections(t_s=people.t_s, positions=people.positions[keep],
                                      confidence=people.confidence[keep], fresh=people.fresh)
        out = []
        for s in obs.scans:
            sp = _scan_world_pose(s, est)
            if not np.all(np.isfinite(sp)) or s.n_beams == 0:
                out.append(s)
                continue
            r = np.array(s.ranges_m, float)
            a = sp[2] + s.angles_rad
            with np.errstate(invalid="ignore"):
                ex = sp[0] + r * np.cos(a)
                ey = sp[1] + r * np.sin(a)
                hit = np.isfinite(r) & (np.hypot(ex - tgt[0], ey - tgt[1]) <= self.radius_m)
            r[hit] = np.inf
            out.append(dataclasses.replace(s, ranges_m=r))
        return dataclasses.replace(obs, scans=tuple(out), people=people)


@dataclass(frozen=True)
class PoseJumpFault(FaultWindow):
    jump_m: float = 1.0
    jump_rad: float = 0.5
    mode: str = "offset"

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(_finite(self.jump_m) and 0 <= self.jump_m <= 1000, "jump_m", "in [0, 1000] m")
        _need(_finite(self.jump_rad) and 0 <= self.jump_rad <= 2 * math.pi, "jump_rad",
              "in [0, 2π] rad")
        _need(self.mode in ("offset", "nan"), "mode", "'offset' or 'nan'")

    def apply(self, st: "FaultState", obs: Any, ctx: "FaultInjector") -> Any:
        est = obs.estimate
        if self.mode == "nan":
            pose = np.full(3, np.nan)
        else:
            if st.offset is None:
                rng = ctx.rng
                a = rng.uniform(-np.pi, np.pi)
                st.offset = np.array([self.jump_m * math.cos(a), self.jump_m * math.sin(a),
                                      rng.choice([-1.0, 1.0]) * self.jump_rad])
            pose = np.asarray(est.pose, float) + st.offset
        return dataclasses.replace(obs, estimate=RobotState(t_s=est.t_s, pose=pose, twist=est.twist))


@dataclass(frozen=True)
class SolverFault(FaultWindow):
    kind: str = "fail"

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(self.kind in ("fail", "nan", "exception"), "kind", "one of 'fail', 'nan', 'exception'")

    def apply(self, st: "FaultState", obs: Any, ctx: "FaultInjector") -> Any:
        ctrl = ctx.stack.controller
        {"fail": ctrl.inject_failure, "nan": ctrl.inject_nan,
         "exception": ctrl.inject_exception}[self.kind](1)
        return obs


@dataclass(frozen=True)
class DeadlineOverrunFault(FaultWindow):
    delay_ms: float = 80.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(_finite(self.delay_ms) and 0 < self.delay_ms <= 5000, "delay_ms", "in (0, 5000] ms")

    def apply(self, st: "FaultState", obs: Any, ctx: "FaultInjector") -> Any:
        ctx.stack.controller.inject_delay(self.delay_ms, 1)
        return obs


@dataclass(frozen=True)
class StageExceptionFault(FaultWindow):
    stage: str = "planning"

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(self.stage in ("perception", "planning", "control"), "stage",
              "one of 'perception', 'planning', 'control'")

    def apply(self, st: "FaultState", obs: Any, ctx: "FaultInjector") -> Any:
        ctx.stage_proxies[self.stage].armed = 1
        return obs


#: ``[faults.<kind>]`` → its config class.
FAULT_KINDS: Dict[str, type] = {
    "lidar_dropout": LidarDropoutFault,
    "nan_ranges": NanRangesFault,
    "range_spikes": RangeSpikesFault,
    "timestamp_jitter": TimestampJitterFault,
    "frozen_scan": FrozenScanFault,
    "false_positives": FalsePositivesFault,
    "missed_target": MissedTargetFault,
    "pose_jump": PoseJumpFault,
    "solver": SolverFault,
    "deadline_overrun": DeadlineOverrunFault,
    "stage_exception": StageExceptionFault,
}

_COMPUTE_KINDS = ("solver", "deadline_overrun", "stage_exception")


@dataclass(frozen=True)
class FaultsConfig(CustomTable):
    """The validated ``[faults]`` table: the faults of every kind, in file order.

    In TOML each kind is a table (``[faults.<kind>]``) or an array of tables
    (``[[faults.<kind>]]``); it is written back as arrays of tables, kinds in first-seen order.
    """

    faults: Tuple[Tuple[str, FaultWindow], ...] = ()

    def __bool__(self) -> bool:
        return bool(self.faults)

    def kinds(self) -> List[str]:
        return sorted({k for k, _ in self.faults})

    @classmethod
    def from_toml(cls, value: Any, where: str, source: str) -> "FaultsConfig":
        return parse_faults(value, source, where)

    def to_toml(self) -> Dict[str, Any]:
        out: Dict[str, Any] = {}
        for kind, cfg in self.faults:
            out.setdefault(kind, []).append(to_table(cfg))
        return out


def parse_faults(table: Any, source: str = "<memory>", where: str = "faults") -> FaultsConfig:
    """Validate a raw ``[faults]`` table; errors are ``ScenarioError``s naming file and key."""
    if not isinstance(table, dict):
        raise ScenarioError(f"{source}: {where}: expected a table, got {table!r}")
    items: List[Tuple[str, FaultWindow]] = []
    for kind, value in table.items():
        cls = FAULT_KINDS.get(kind)
        if cls is None:
            raise ScenarioError(
                f"{source}: {where}.{kind}: unknown fault kind; allowed: {', '.join(FAULT_KINDS)}"
            )
        if isinstance(value, dict):
            items.append((kind, parse_dataclass(cls, value, f"{where}.{kind}", source)))
        elif isinstance(value, list) and value:
            for i, v in enumerate(value):
                items.append((kind, parse_dataclass(cls, v, f"{where}.{kind}[{i}]", source)))
        else:
            raise ScenarioError(
                f"{source}: {where}.{kind}: expected a table ([faults.{kind}]) or a non-empty "
                f"array of tables ([[faults.{kind}]]), got {value!r}"
            )
    return FaultsConfig(tuple(items))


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


# ---------------------------------------------------------------------------------- injector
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


def _map_ranges(cfg, scans: Tuple[Scan, ...], edit) -> Tuple[Scan, ...]:
    """Scans of the fault's sensors with ``edit(ranges)`` applied in place to a copy of the ranges
    (empty scans and other sensors pass through unchanged)."""
    out = []
    for s in scans:
        if not _sensor_ok(cfg, s) or s.n_beams == 0:
            out.append(s)
            continue
        r = np.array(s.ranges_m, float)
        edit(r)
        out.append(dataclasses.replace(s, ranges_m=r))
    return tuple(out)


def _sensor_ok(cfg: Any, scan: Scan) -> bool:
    sensors = getattr(cfg, "sensors", ())
    return not sensors or scan.sensor in sensors


def _scan_world_pose(scan: Scan, est: RobotState) -> np.ndarray:
    """The sensor's world pose: the scan's own ``origin_pose``, else composed from the estimate."""
    if scan.origin_pose is not None:
        return np.asarray(scan.origin_pose, float)
    return sensor_world_pose(est.pose, scan.mount_pose)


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
        needs_stack = kinds & {*_COMPUTE_KINDS, "missed_target"}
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
                attr = {"perception": "perception", "planning": "planner",
                        "control": "controller"}[cfg.stage]
                self.stage_proxies[cfg.stage] = _wrap_stage(self.stack, attr)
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
        tgt = getattr(last, "target", None)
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
        pstatus = getattr(last, "status", "n/a") if last is not None else "n/a"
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
        stack_counts = dict(getattr(self.stack, "fault_counts", {}) or {})
        return {
            "kinds": kinds,
            "injected_steps": injected,
            "windows": windows,
            "command_status": {k: dict(self.outcome.get(k, {})) for k in kinds},
            "perception_status": {k: dict(self.perception_outcome.get(k, {})) for k in kinds},
            "stack_fault_counts": stack_counts,
            "nonfinite_commands": self.nonfinite_commands,
        }
