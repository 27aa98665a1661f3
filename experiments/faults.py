"""Fault injection for robustness runs: sensor, detector, pose and compute faults.

A scenario's ``[faults]`` table holds one sub-table (or an array of tables) per fault kind.  Each
kind is a frozen dataclass (its parameters, validated on load) with its own ``apply()``: the
observation with the fault applied (scans, people detections, pose estimate), or a compute fault
armed in the stack.  ``experiments.fault_injector.FaultInjector``, the first hook of every
``experiments.episode.Episode`` of a scenario with faults, calls them at the steps they hit.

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
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Dict, List, Sequence, Tuple

import numpy as np

from experiments.schema import CustomTable, ScenarioError, parse_dataclass, to_table
from pipeline.types import PeopleDetections, RobotState, Scan, sensor_world_pose

if TYPE_CHECKING:  # the injector passes itself and the fault's state to apply()
    from experiments.fault_injector import FaultInjector, FaultState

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

    start_s: float = field(default=0.0, metadata={"range": "[0, 1e6]"})
    duration_s: float = field(default=1.0e9, metadata={"range": "(0, 1e9]"})
    period_s: float = field(default=0.0, metadata={"range": "[0, 1e6]"})
    probability: float = field(default=1.0, metadata={"range": "[0, 1]"})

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

COMPUTE_KINDS = ("solver", "deadline_overrun", "stage_exception")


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
