"""Fault injection for robustness runs: sensor, detector, pose and compute faults (DESIGN §6).

A scenario's ``[faults]`` table holds one sub-table (or an array of tables) per fault kind; the
runner calls :func:`build_fault_injector` once and then, every control step and before the policy,
``scans, people, est = injector.apply(k, t_s, scans, people, est)``.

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
counts.  Faults that touch the stack (compute faults, ``missed_target``) need a policy with a
``.stack`` (``experiments.wiring.StackPolicy``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from experiments.schema import CustomTable, ScenarioError, parse_dataclass, to_table
from pipeline.types import PeopleDetections, RobotState, Scan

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
    "parse_faults",
    "build_fault_injector",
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


@dataclass(frozen=True)
class TimestampJitterFault(FaultWindow):
    std_s: float = 0.05
    max_s: float = 0.5

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(_finite(self.std_s) and self.std_s > 0, "std_s", "a number > 0 s")
        _need(_finite(self.max_s) and self.max_s > 0, "max_s", "a number > 0 s")


@dataclass(frozen=True)
class FrozenScanFault(FaultWindow):
    sensors: Tuple[str, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_sensors(self.sensors)


@dataclass(frozen=True)
class FalsePositivesFault(FaultWindow):
    count: int = 10
    radius_m: float = 3.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(1 <= self.count <= 1000, "count", "an integer in [1, 1000]")
        _need(0 < self.radius_m <= 100, "radius_m", "in (0, 100] m")


@dataclass(frozen=True)
class MissedTargetFault(FaultWindow):
    radius_m: float = 0.7

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(0 < self.radius_m <= 5, "radius_m", "in (0, 5] m")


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


@dataclass(frozen=True)
class SolverFault(FaultWindow):
    kind: str = "fail"

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(self.kind in ("fail", "nan", "exception"), "kind", "one of 'fail', 'nan', 'exception'")


@dataclass(frozen=True)
class DeadlineOverrunFault(FaultWindow):
    delay_ms: float = 80.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(_finite(self.delay_ms) and 0 < self.delay_ms <= 5000, "delay_ms", "in (0, 5000] ms")


@dataclass(frozen=True)
class StageExceptionFault(FaultWindow):
    stage: str = "planning"

    def __post_init__(self) -> None:
        super().__post_init__()
        _need(self.stage in ("perception", "planning", "control"), "stage",
              "one of 'perception', 'planning', 'control'")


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
class _State:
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


def _sensor_world_pose(scan: Scan, est: RobotState) -> np.ndarray:
    if scan.origin_pose is not None:
        return np.asarray(scan.origin_pose, float)
    x, y, th = (float(v) for v in est.pose)
    mx, my, mth = (float(v) for v in scan.mount_pose)
    c, s = math.cos(th), math.sin(th)
    return np.array([x + c * mx - s * my, y + s * mx + c * my, th + mth])


class FaultInjector:
    """Applies the configured faults every control step (deterministic given its ``rng``)."""

    def __init__(self, config: FaultsConfig, rng: np.random.Generator, policy: Any = None,
                 source: str = "<memory>") -> None:
        self.config = config
        self.rng = rng
        self.states = [_State(kind, cfg) for kind, cfg in config.faults]
        self.stack = getattr(policy, "stack", None)
        self._perception: Optional[_FaultyStage] = None
        self._stage_proxies: Dict[str, _FaultyStage] = {}
        self._pending: List[str] = []  # kinds hit at the previous step (outcome not seen yet)
        self.outcome: Dict[str, Dict[str, int]] = {}
        self.perception_outcome: Dict[str, Dict[str, int]] = {}
        self.nonfinite_commands = 0
        self._truth: Any = None
        kinds = {k for k, _ in config.faults}
        needs_stack = kinds & set(_COMPUTE_KINDS)
        if self.stack is None:
            if needs_stack or "missed_target" in kinds:
                k = sorted(needs_stack | ({"missed_target"} & kinds))[0]
                raise ScenarioError(f"{source}: faults.{k}: needs the pipeline stack policy")
            return
        if hasattr(self.stack, "perception"):
            self._perception = _wrap_stage(self.stack, "perception")
        if "missed_target" in kinds:
            self._spy_ground_truth()
        ctrl = getattr(self.stack, "controller", None)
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
                self._stage_proxies[cfg.stage] = _wrap_stage(self.stack, attr)
        if "perception" in self._stage_proxies:
            self._perception = self._stage_proxies["perception"]

    def _spy_ground_truth(self) -> None:
        """Remember the ground truth the runner hands to the stack (experiments/ may hold it), so
        that a missed target is the *real* person, not only where perception believes it is."""
        inner = self.stack.step

        def step(*args: Any, **kwargs: Any) -> Any:
            self._truth = kwargs.get("ground_truth")
            return inner(*args, **kwargs)

        self.stack.step = step

    # ------------------------------------------------------------------ outcome bookkeeping
    def _collect_outcome(self) -> None:
        if not self._pending or self.stack is None:
            self._pending = []
            return
        cmd = getattr(self.stack, "_last_cmd", None)
        status = "none" if cmd is None else cmd.status.value
        if cmd is not None and not (math.isfinite(cmd.v_mps) and math.isfinite(cmd.omega_radps)):
            self.nonfinite_commands += 1
        last = self._perception.last if self._perception is not None else None
        pstatus = getattr(last, "status", "n/a") if last is not None else "n/a"
        for kind in self._pending:
            d = self.outcome.setdefault(kind, {})
            d[status] = d.get(status, 0) + 1
            p = self.perception_outcome.setdefault(kind, {})
            p[pstatus] = p.get(pstatus, 0) + 1
        self._pending = []

    def _target_estimate(self, t_s: float) -> Optional[np.ndarray]:
        """The target's position now: ground truth of the last step moved on at its velocity,
        else the perception stage's last estimate."""
        tgt = None
        gt = self._truth
        if gt is not None and hasattr(gt, "target"):
            try:
                tgt = gt.target()
            except Exception:  # noqa: BLE001 - a view without a target
                tgt = None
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

    # ------------------------------------------------------------------ the step
    def apply(self, k: int, t_s: float, scans: Sequence[Scan], people: Optional[PeopleDetections],
              est: RobotState):
        """Faulty ``(scans, people, est)`` for control step ``k`` at ``t_s``."""
        self._collect_outcome()
        scans = tuple(scans)
        hit_kinds: List[str] = []
        for st in self.states:
            w = st.cfg.window_index(t_s)
            if w < 0:
                st.window = -1
                continue
            onset = w != st.window
            if onset:
                st.window = w
                st.windows += 1
                st.frozen = None
                st.offset = None
            if not (st.cfg.probability >= 1.0 or self.rng.random() < st.cfg.probability):
                continue
            st.hits += 1
            hit_kinds.append(st.kind)
            scans, people, est = self._apply_one(st, t_s, scans, people, est)
        self._pending = hit_kinds
        return scans, people, est

    def _apply_one(self, st: _State, t_s: float, scans: Tuple[Scan, ...],
                   people: Optional[PeopleDetections], est: RobotState):
        cfg, rng = st.cfg, self.rng
        if isinstance(cfg, LidarDropoutFault):
            out = []
            for s in scans:
                if not _sensor_ok(cfg, s):
                    out.append(s)
                elif cfg.remove:
                    continue
                elif not cfg.sectors:
                    out.append(dataclasses.replace(s, ranges_m=np.full(s.n_beams, np.inf)))
                else:
                    r = np.array(s.ranges_m, float)
                    for lo, hi in cfg.sectors:
                        span = hi - lo
                        d = np.mod(s.angles_rad - lo, 2 * np.pi)
                        r[d <= span + 1e-12] = np.inf
                    out.append(dataclasses.replace(s, ranges_m=r))
            return tuple(out), people, est
        if isinstance(cfg, NanRangesFault):
            def corrupt(r: np.ndarray) -> None:
                m = rng.random(r.shape[0]) < cfg.fraction
                if cfg.value == "mixed":
                    vals = np.array([np.nan, np.inf, -np.inf])[rng.integers(0, 3, r.shape[0])]
                    r[m] = vals[m]
                else:
                    r[m] = float(cfg.value)

            return _map_ranges(cfg, scans, corrupt), people, est
        if isinstance(cfg, RangeSpikesFault):
            def spike(r: np.ndarray) -> None:
                m = rng.random(r.shape[0]) < cfg.fraction
                r[m] = rng.uniform(cfg.min_m, cfg.max_m, int(m.sum()))

            return _map_ranges(cfg, scans, spike), people, est
        if isinstance(cfg, TimestampJitterFault):
            def jit(t: float) -> float:
                return float(t + np.clip(rng.normal(0.0, cfg.std_s), -cfg.max_s, cfg.max_s))

            scans = tuple(dataclasses.replace(s, t_s=jit(s.t_s)) for s in scans)
            if people is not None:
                people = dataclasses.replace(people, t_s=jit(people.t_s))
            est = RobotState(t_s=jit(est.t_s), pose=est.pose, twist=est.twist)
            return scans, people, est
        if isinstance(cfg, FrozenScanFault):
            if st.frozen is None:
                st.frozen = scans
                return scans, people, est
            frozen = {s.sensor: s for s in st.frozen}
            out = tuple(frozen.get(s.sensor, s) if _sensor_ok(cfg, s) else s for s in scans)
            return out, people, est
        if isinstance(cfg, FalsePositivesFault):
            c = np.asarray(est.pose[:2], float)
            if not np.all(np.isfinite(c)):
                c = np.zeros(2)
            rad = cfg.radius_m * np.sqrt(rng.random(cfg.count))
            ang = rng.uniform(-np.pi, np.pi, cfg.count)
            fake = c + np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
            base = people.positions if people is not None else np.zeros((0, 2))
            conf = people.confidence if people is not None else np.zeros(0)
            people = PeopleDetections(
                t_s=t_s, positions=np.vstack([base, fake]),
                confidence=np.concatenate([conf, rng.uniform(0.3, 1.0, cfg.count)]), fresh=True,
            )
            return scans, people, est
        if isinstance(cfg, MissedTargetFault):
            tgt = self._target_estimate(t_s)
            if tgt is None:
                return scans, people, est
            if people is not None and len(people):
                keep = np.linalg.norm(people.positions - tgt, axis=1) > cfg.radius_m
                people = PeopleDetections(t_s=people.t_s, positions=people.positions[keep],
                                          confidence=people.confidence[keep], fresh=people.fresh)
            out = []
            for s in scans:
                sp = _sensor_world_pose(s, est)
                if not np.all(np.isfinite(sp)) or s.n_beams == 0:
                    out.append(s)
                    continue
                r = np.array(s.ranges_m, float)
                a = sp[2] + s.angles_rad
                with np.errstate(invalid="ignore"):
                    ex = sp[0] + r * np.cos(a)
                    ey = sp[1] + r * np.sin(a)
                    hit = np.isfinite(r) & (np.hypot(ex - tgt[0], ey - tgt[1]) <= cfg.radius_m)
                r[hit] = np.inf
                out.append(dataclasses.replace(s, ranges_m=r))
            return tuple(out), people, est
        if isinstance(cfg, PoseJumpFault):
            if cfg.mode == "nan":
                pose = np.full(3, np.nan)
            else:
                if st.offset is None:
                    a = rng.uniform(-np.pi, np.pi)
                    st.offset = np.array([cfg.jump_m * math.cos(a), cfg.jump_m * math.sin(a),
                                          rng.choice([-1.0, 1.0]) * cfg.jump_rad])
                pose = np.asarray(est.pose, float) + st.offset
            return scans, people, RobotState(t_s=est.t_s, pose=pose, twist=est.twist)
        ctrl = getattr(self.stack, "controller", None)
        if isinstance(cfg, SolverFault):
            {"fail": ctrl.inject_failure, "nan": ctrl.inject_nan,
             "exception": ctrl.inject_exception}[cfg.kind](1)
            return scans, people, est
        if isinstance(cfg, DeadlineOverrunFault):
            ctrl.inject_delay(cfg.delay_ms, 1)
            return scans, people, est
        if isinstance(cfg, StageExceptionFault):
            self._stage_proxies[cfg.stage].armed = 1
            return scans, people, est
        raise TypeError(f"unknown fault config {type(cfg).__name__}")  # pragma: no cover

    # ------------------------------------------------------------------ report
    def summary(self) -> Dict[str, Any]:
        """Per kind: windows, injected steps, command/perception status at those steps."""
        self._collect_outcome()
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


def build_fault_injector(scenario: Any, rng: np.random.Generator, policy: Any = None) -> FaultInjector:
    """The runner's hook: the injector of ``scenario.faults`` (validated when it was loaded)."""
    return FaultInjector(scenario.faults, rng, policy, scenario.source)
