"""Driving blind: every LIDAR scan message lost (perception "empty_scan") → a bounded brake.

``StackConfig.blind_timeout_s`` (0.5 s) after the scans stop the stack overrides the controller
with ``Command.brake`` (status "brake", counted in ``fault_counts["blind"]``, logged once), and it
resumes, rate-limited, when the scans come back.  Before this, the robot kept driving at 0.5 m/s
along the coasted target.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from experiments.config import load_scenario, resolve_scenario, with_overrides
from experiments.runner import run_episode
from experiments.wiring import build_policy
from pipeline.stack import Stack, StackConfig
from pipeline.types import CommandStatus, RobotLimits, RobotState
from tests.regression.test_faults import _close, _Recorder, _assert_safe, _window

LIM = RobotLimits()
DT = 0.05
LOSS_START, LOSS_S = 4.0, 3.0
END_S = 12.0  # past the chooser's lost_timeout_s (5 s): the search around the prediction too


class _MsgRecorder(_Recorder):
    def on_decision(self, obs, decision):
        super().on_decision(obs, decision)
        self.rows[-1]["message"] = decision.command.message
        self.rows[-1]["blind_count"] = self.stack.fault_counts.get("blind", 0)


@pytest.fixture(scope="module")
def blind_run(tmp_path_factory):
    """``fault_lidar_dropout``'s scene with one 3 s total scan loss (``remove = true``) at 4 s."""
    sc = load_scenario(resolve_scenario("fault_lidar_dropout"))
    sc = with_overrides(sc, {"duration_s": END_S, "faults.lidar_dropout": {
        "start_s": LOSS_START, "duration_s": LOSS_S, "remove": True}})
    policy = build_policy(sc, sc.seed)
    pol = _MsgRecorder(policy.stack)
    logger = logging.getLogger("pipeline.stack")
    records = []

    class _H(logging.Handler):
        def emit(self, record):
            records.append(record)

    h = _H(level=logging.WARNING)
    logger.addHandler(h)
    try:
        res = run_episode(sc, out_dir=tmp_path_factory.mktemp("blind") / "blind", rerun=False,
                          policy=policy, hooks=[pol])
    finally:
        logger.removeHandler(h)
    _assert_safe(pol.rows, res.metrics)
    return pol.rows, res.metrics, records


def test_total_scan_loss_brakes_to_a_stop_within_1_5_s(blind_run):
    rows, m, _ = blind_run
    before = _window(rows, 3.0, LOSS_START)
    assert np.median([abs(r["v"]) for r in before]) > 0.3  # it was following the target
    blind = _window(rows, LOSS_START, LOSS_START + LOSS_S)
    assert blind and all(r["perception"] == "empty_scan" for r in blind)
    # the first blind_timeout_s: the controller still drives (a single lost scan is no reason)
    assert all(r["status"] != "brake" for r in _window(rows, LOSS_START, LOSS_START + 0.45))
    # then a bounded brake, said in the status and the message, until the scans come back
    braking = _window(rows, LOSS_START + 0.5, LOSS_START + LOSS_S)
    assert all(r["status"] == "brake" and r["stack"] == "brake" for r in braking)
    assert all("driving blind" in r["message"] for r in braking)
    stopped = [r["t"] for r in blind if abs(r["v"]) <= 0.05]
    assert stopped and stopped[0] - LOSS_START <= 1.5
    assert all(abs(r["v"]) <= 0.05 for r in _window(rows, LOSS_START + 1.5, LOSS_START + LOSS_S))
    for a, b in zip(rows, rows[1:]):  # decelerates at most at the acceleration limits
        if b["status"] == "brake":
            assert abs(b["v"]) <= abs(a["v"]) + 1e-9
            assert abs(b["v"] - a["v"]) <= LIM.accel_max_mps2 * DT + 1e-9
            assert abs(b["w"] - a["w"]) <= LIM.ang_accel_max_radps2 * DT + 1e-9
    assert m["collisions"] == 0


def test_blind_brake_is_counted_logged_once_and_normal_driving_resumes(blind_run):
    rows, m, records = blind_run
    n_brake = sum(r["status"] == "brake" and "driving blind" in r["message"] for r in rows)
    assert n_brake >= len(_window(rows, LOSS_START + 0.5, LOSS_START + LOSS_S))
    assert m["pipeline"]["fault_counts"]["blind"] == rows[-1]["blind_count"] == n_brake
    assert len([r for r in records if "driving blind" in r.getMessage()]) == 1
    # scans back: no more braking, a smooth (rate-limited) restart towards the target's predicted
    # position (the target itself walked out of the 3 m analysis radius meanwhile); nobody else is
    # taken for it, not even by the search after lost_timeout_s (the two bystanders walking
    # elsewhere during the loss are known not to be the target)
    after = _window(rows, LOSS_START + LOSS_S, END_S)
    assert all(r["status"] != "brake" for r in after)
    for a, b in zip(after, after[1:]):
        assert abs(b["v"] - a["v"]) <= LIM.accel_max_mps2 * DT + 1e-6
    assert max(abs(r["v"]) for r in after) > 0.2
    assert not any(r["visible"] and not _close(r, 0.7) for r in after)
    assert all(math.isfinite(r["v"]) and math.isfinite(r["w"]) for r in rows)


# ------------------------------------------------------------------------------ unit level
def _state(t):
    return RobotState(t_s=t, pose=np.zeros(3), twist=np.zeros(2))


def test_blind_timer_counts_consecutive_blind_steps_and_resets():
    stack = Stack(StackConfig(blind_timeout_s=0.5))
    seq = []
    for k in range(30):
        t = k * DT
        scans = () if k < 20 else None  # both give "empty_scan"
        if k == 12:
            t = float("nan")  # a NaN clock counts one control period
        cmd, info = stack.step(scans, _state(t), None, t)
        assert info.perception_status == "empty_scan"
        seq.append(cmd.status)
    first = seq.index(CommandStatus.BRAKE)
    assert first == 10  # 0.5 s after the first blind step
    assert all(s is CommandStatus.BRAKE for s in seq[first:])
    assert stack.fault_counts["blind"] == 30 - first
    stack.reset()
    assert "blind" not in stack.fault_counts
    cmd, _ = stack.step((), _state(0.0), None, 0.0)
    assert cmd.status is not CommandStatus.BRAKE  # the timer restarts with the episode


def test_blind_timeout_must_be_finite_and_non_negative():
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="blind_timeout_s"):
            StackConfig(blind_timeout_s=bad)
