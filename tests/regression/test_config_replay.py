"""A run folder's config.toml reproduces the run, and the robot's limits bind the whole pipeline.

- ``qolo run RUN/config.toml`` gives the same metrics.json as the run that wrote it (apart from
  the wall-clock fields ``compute``, ``realtime_factor``, ``wall_time_s``);
- with ``[robot] v_max_mps = 0.4`` no command above 0.4 m/s is ever issued, whichever controller,
  even when the DS planner asks for 1 m/s.
"""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from experiments.cli import main
from sim.config import TABLE_6_1, PhysicsConfig

WALL_CLOCK = ("compute", "realtime_factor", "wall_time_s")


def _only_run(scenario_dir):
    """The one run folder under ``scenario_dir`` (a run with --set overrides is in
    ``<seed>-<hash>``: experiments.runner.run_folder)."""
    runs = sorted(p for p in scenario_dir.iterdir() if not p.name.startswith("."))
    assert len(runs) == 1, runs
    return runs[0]


def _metrics(run_dir):
    m = json.loads((run_dir / "metrics.json").read_text())
    return {k: v for k, v in m.items() if k not in WALL_CLOCK}


def test_run_is_reproduced_from_its_own_config_toml(tmp_path, capsys):
    common = ["--quiet", "--no-rerun"]
    assert main(["run", "demo_crowd_follow", "--seed", "3", "--out", str(tmp_path / "a"),
                 "--set", "duration_s=2.0", "--set", "pipeline.deadline_ms=10000",
                 "--set", "sim.noise.input_frac=0.05", *common]) == 0
    first = _only_run(tmp_path / "a" / "demo_crowd_follow")
    assert first.name.startswith("3-")  # overrides: not the plain run's folder
    cfg = tomllib.loads((first / "config.toml").read_text())
    assert cfg["seed"] == 3 and cfg["duration_s"] == 2.0 and cfg["sim"]["noise"]["input_frac"] == 0.05
    assert not (first / "scenario.json").exists()
    assert main(["run", str(first / "config.toml"), "--out", str(tmp_path / "b"), *common]) == 0
    second = tmp_path / "b" / "demo_crowd_follow" / first.name  # the replay finds its folder
    assert _metrics(second) == _metrics(first)
    assert (second / "config.toml").read_text().split("\n", 2)[2] == \
        (first / "config.toml").read_text().split("\n", 2)[2]  # same tree (header names the source)
    capsys.readouterr()


@pytest.mark.parametrize("controller", [
    ["--set", "pipeline.control.controller=nmpc_velocity"],
    ["--set", "pipeline.control.controller=nmpc_position"],
    ["--set", "pipeline.control.controller=bounded_mpc"],
    ["--set", "pipeline.control.controller=stabilized_feedback"],
    ["--set", "pipeline.control.controller=go_to_goal"],
])
def test_robot_speed_limit_binds_every_command(tmp_path, capsys, controller):
    assert main(["run", "thesis_ch6_static_ellipses", "--out", str(tmp_path), "--quiet",
                 "--no-rerun", "--set", "duration_s=4.0", "--set", "robot.v_max_mps=0.4",
                 "--set", "pipeline.planning.max_speed_mps=1.0", *controller]) == 0
    capsys.readouterr()
    d = np.load(_only_run(tmp_path / "thesis_ch6_static_ellipses") / "trajectory.npz")
    v = d["command"][:, 0]
    assert np.all(np.isfinite(v))
    assert v.max() <= 0.4 + 1e-9, v.max()
    assert v.max() > 0.3  # the limit is what binds (the planner asks for more)


@pytest.mark.parametrize("rate_limit", [True, False])
def test_rate_limit_key_switches_the_acceleration_limits_in_closed_loop(tmp_path, capsys, rate_limit):
    """``robot.rate_limit = false``: speed limits only (thesis §6.4.1 Test 1), drive and MPC."""
    flag = "true" if rate_limit else "false"
    assert main(["run", "thesis_ch8_sim_target_test1", "--out", str(tmp_path), "--quiet",
                 "--no-rerun", "--set", "duration_s=3.0", "--set", f"robot.rate_limit={flag}"]) == 0
    capsys.readouterr()
    d = np.load(_only_run(tmp_path / "thesis_ch8_sim_target_test1") / "trajectory.npz")
    cmd = d["command"]
    assert np.all(np.isfinite(cmd)) and np.all(np.abs(cmd[:, 0]) <= TABLE_6_1.v_max_mps + 1e-9)
    accel = np.abs(np.diff(cmd, axis=0)).max(axis=0) / PhysicsConfig().control_dt_s
    a_max = np.array([TABLE_6_1.accel_max_mps2, TABLE_6_1.ang_accel_max_radps2])
    if rate_limit:
        assert np.all(accel <= a_max + 1e-6), accel
    else:
        assert np.any(accel > a_max), accel  # the MPC uses the freedom
