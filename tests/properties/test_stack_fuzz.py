"""Fuzz ``Stack.step``: whatever the inputs (NaN/inf/negative ranges, empty or odd scans, random
obstacles and targets, NaN or huge states, time going backwards), the command is finite, within
thesis Table 6.1, rate-limited between steps, and carries a valid status."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.stack import Stack, StackConfig
from pipeline.types import CommandStatus, Obstacles, PeopleDetections, RobotState, Scan, Target

PERCEPTION_STATUSES = {"ok", "bad_pose", "empty_scan", "detector_error", "target_occluded",
                       "target_lost", "no_target", "error"}
STACK_STATUSES = {s.value for s in CommandStatus}

SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

weird = st.one_of(
    st.floats(-50.0, 50.0),
    st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 1e12, -1e12, 1e-300]),
)
coord = st.one_of(st.floats(-10.0, 10.0), st.sampled_from([math.nan, math.inf, 1e9]))
rng_val = st.one_of(st.floats(-1.0, 10.0), st.sampled_from([math.nan, math.inf, -math.inf, 0.0, 1e9]))


@functools.lru_cache(maxsize=None)
def _stack(source: str) -> Stack:
    cfg = StackConfig(perception_source=source)
    return Stack(cfg, seed=0, goal_xy=np.array([5.0, 0.0]) if source == "ground_truth" else None)


@st.composite
def scans(draw):
    out = []
    for name in draw(st.lists(st.sampled_from(["front", "rear"]), max_size=2)):
        n = draw(st.integers(0, 90))
        kind = draw(st.sampled_from(["random", "ring", "all_inf", "all_nan"]))
        if kind == "random":
            r = draw(st.lists(rng_val, min_size=n, max_size=n))
        elif kind == "ring":
            r = [draw(st.floats(0.05, 6.0))] * n
        else:
            r = [math.inf if kind == "all_inf" else math.nan] * n
        mount = [0.3, 0.0, 0.0] if name == "front" else [-0.5, 0.0, math.pi]
        if draw(st.booleans()):
            mount = [draw(weird), draw(weird), draw(weird)]
        origin = None if draw(st.booleans()) else [draw(coord), draw(coord), draw(weird)]
        out.append(Scan(t_s=draw(weird), sensor=name, mount_pose=mount,
                        angles_rad=np.linspace(-math.pi, math.pi, n, endpoint=False),
                        ranges_m=np.asarray(r, float), max_range_m=6.0, origin_pose=origin))
    return tuple(out)


@st.composite
def states(draw):
    pose = [draw(coord), draw(coord), draw(weird)]
    twist = [draw(weird), draw(weird)]
    return RobotState(t_s=draw(weird), pose=pose, twist=twist)


@st.composite
def people(draw):
    if draw(st.booleans()):
        return None
    k = draw(st.integers(0, 12))
    pos = [[draw(coord), draw(coord)] for _ in range(k)]
    return PeopleDetections(t_s=draw(weird), positions=np.asarray(pos, float).reshape(-1, 2),
                            fresh=draw(st.booleans()))


@st.composite
def obstacles(draw):
    k = draw(st.integers(0, 8))
    if k == 0:
        return Obstacles.empty()
    f = lambda: [draw(weird) for _ in range(k)]  # noqa: E731
    ax = st.one_of(st.floats(0.0, 3.0), st.sampled_from([math.nan, math.inf, -0.5, 1e9]))
    return Obstacles(
        center=np.column_stack([[draw(coord) for _ in range(k)], [draw(coord) for _ in range(k)]]),
        velocity=np.column_stack([f(), f()]),
        axes_m=np.asarray([[draw(ax), draw(ax)] for _ in range(k)], float),
        angle_rad=np.asarray(f(), float),
        margin_m=np.asarray([draw(st.floats(0.0, 1.0)) for _ in range(k)], float),
        track_id=np.arange(k),
    )


@st.composite
def targets(draw):
    if draw(st.booleans()):
        return None
    return Target(position=[draw(coord), draw(coord)], velocity=[draw(weird), draw(weird)],
                  track_id=draw(st.integers(-1, 5)), confidence=draw(st.floats(0.0, 1.0)),
                  visible=draw(st.booleans()), radius_m=draw(st.floats(0.0, 2.0)),
                  t_s=draw(weird))


@dataclass
class _Truth:
    peds: Obstacles
    static: Obstacles
    tgt: Optional[Target]

    def pedestrian_obstacles(self):
        return self.peds

    def static_obstacles(self):
        return self.static

    def target(self):
        return self.tgt


@st.composite
def step_inputs(draw):
    return dict(scans=draw(scans()), state=draw(states()), people=draw(people()),
                t_s=draw(weird), truth=_Truth(draw(obstacles()), draw(obstacles()), draw(targets())))


def _check_sequence(stack: Stack, steps) -> None:
    stack.reset()
    lim = stack.config.control.limits
    dt = stack.config.control.dt_s
    prev = None
    for s in steps:
        cmd, info = stack.step(s["scans"], s["state"], s["people"], s["t_s"], ground_truth=s["truth"])
        v, w = cmd.v_mps, cmd.omega_radps
        assert math.isfinite(v) and math.isfinite(w), (v, w)
        assert lim.v_min_mps - 1e-9 <= v <= lim.v_max_mps + 1e-9, v
        assert abs(w) <= lim.omega_max_radps + 1e-9, w
        if prev is not None:  # Eq. 6.33: |u - u_prev| <= dt * acc (after the first step)
            assert abs(v - prev[0]) <= lim.accel_max_mps2 * dt + 1e-6, (prev, v)
            assert abs(w - prev[1]) <= lim.ang_accel_max_radps2 * dt + 1e-6, (prev, w)
        assert isinstance(cmd.status, CommandStatus)
        assert info.status in STACK_STATUSES, info.status
        assert info.perception_status in PERCEPTION_STATUSES, info.perception_status
        if info.errors:
            assert cmd.status is not CommandStatus.OK
        prev = (v, w)


@SETTINGS
@given(st.lists(step_inputs(), min_size=1, max_size=6))
def test_lidar_stack_fuzz(steps):
    _check_sequence(_stack("lidar"), steps)


@SETTINGS
@given(st.lists(step_inputs(), min_size=1, max_size=6))
def test_ground_truth_stack_fuzz(steps):
    """Random obstacles (NaN centres, zero/negative/inf axes) and targets straight into planning."""
    _check_sequence(_stack("ground_truth"), steps)


def test_nominal_sequence_is_ok():
    """Sanity: plain inputs give an "ok" command (the fuzz is not vacuous)."""
    stack = _stack("lidar")
    stack.reset()
    n = 360
    sc = Scan(t_s=0.0, sensor="front", mount_pose=[0.3, 0.0, 0.0],
              angles_rad=np.linspace(-math.pi, math.pi, n, endpoint=False),
              ranges_m=np.full(n, np.inf))
    cmd, info = stack.step((sc,), RobotState(t_s=0.0, pose=[0.0, 0.0, 0.0]), None, 0.0)
    assert cmd.status is CommandStatus.OK and info.status == "ok"
