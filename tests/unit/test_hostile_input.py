"""Hostile scenario input: each class of input that once crashed, hung, escaped its folder or wrote
non-standard JSON is now refused at load time (exit 2, one keyed line, nothing written), or runs.

Classes: obstacle geometry that crashed MuJoCo; non-finite weights and oversized crowds that hung;
non-finite limits that made the brake NaN; names and datasets that reached outside their folders;
NaN in JSON files; bad input that exited 1 without naming a key.  Each has the load-time check
and, where the simulator or the pipeline can be built without the loader (gym, dm_env, tests),
the defence in depth of the layer itself.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiments.cli import main
from experiments.io import atomic_write_json, dumps_json
from pipeline.control import ControlConfig, make_controller
from pipeline.control.nmpc_problem import NmpcProblem
from pipeline.types import Command, CommandStatus, PlannerOutput, RobotLimits, RobotState
from sim.config import ObstacleSpec, RobotSpec
from sim.pedestrians import PedestrianSpec
from tests.unit.test_bad_config import GOOD, _run_bad

ROOT = Path(__file__).resolve().parents[2]


def _files(folder: Path):
    return sorted(p for p in folder.rglob("*") if p.is_file())


# --------------------------------------------------------------- 1. geometry that crashed MuJoCo
@pytest.mark.parametrize("obstacle,needles", [
    ("shape = 'box'\ncenter = [2.0, 0.0]\nangle_rad = nan", ("obstacles[0].angle_rad", "finite")),
    ("shape = 'box'\ncenter = [2.0, 0.0]\nangle_rad = inf", ("obstacles[0].angle_rad", "finite")),
    ("shape = 'wall'\nstart = [-1e300, 2.0]\nend = [1e300, 2.0]",
     ("obstacles[0].start", "[-10000, 10000]")),
    ("shape = 'circle'\ncenter = [1e5, 0.0]", ("obstacles[0].center", "[-10000, 10000]")),
    ("shape = 'ellipse'\nsemi_axes = [1e300, 1.0]", ("obstacles[0].semi_axes", "[0.001, 1000]")),
    ("shape = 'ellipse'\nheight_m = 1e-300", ("obstacles[0].height_m", "[0.02, 100]")),
    ("shape = 'box'\nhalf_extents = [0.0, 1.0]", ("obstacles[0].half_extents", "[0.001, 1000]")),
    ("shape = 'wall'\nstart = [1.0, 1.0]\nend = [1.0, 1.0000001]", ("obstacles[0].end", "1 mm")),
])
def test_obstacle_geometry_outside_the_world_bound_is_refused(tmp_path, capsys, obstacle, needles):
    err = _run_bad(tmp_path, capsys, GOOD + "\n[[obstacles]]\n" + obstacle + "\n")
    for n in needles:
        assert n in err, (n, err)


@pytest.mark.parametrize("kwargs", [
    dict(shape="box", angle_rad=math.nan),
    dict(shape="wall", start=(-1e300, 2.0), end=(1e300, 2.0)),
    dict(shape="circle", center=(math.inf, 0.0)),
    dict(shape="ellipse", semi_axes=(math.nan, 1.0)),
])
def test_the_simulator_refuses_non_finite_geometry_itself(kwargs):
    # Defence in depth: a spec built without the loader (gym, dm_env, tests) names the obstacle.
    with pytest.raises(ValueError, match=r"obstacle 'pillar' \("):
        ObstacleSpec(name="pillar", **kwargs)


def test_geometry_at_the_world_bound_runs_with_finite_metrics(tmp_path):
    # The largest valid wall (end to end across the world): MuJoCo's distance functions stay
    # finite; run in a subprocess so that a segfault would fail the test, not kill the suite.
    path = tmp_path / "edge.toml"
    path.write_text(GOOD + "\n[[obstacles]]\nshape = 'wall'\nstart = [-10000.0, 2.0]\n"
                    "end = [10000.0, 2.0]\n[[obstacles]]\nshape = 'box'\ncenter = [9999.0, -9999.0]"
                    "\nhalf_extents = [1000.0, 0.001]\nangle_rad = 1000.0\n")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "experiments.cli", "run", str(path), "--out",
                        str(out), "--quiet", "--no-rerun"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=240, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "ok" / "0" / "metrics.json").read_text())
    assert 1.4 < m["min_clearance_obstacles_m"] < 1.7  # the wall's face 2 m − 0.05 from the axis


# --------------------------------------------------------------- 2. hangs
@pytest.mark.parametrize("extra,needles", [
    ("[pipeline.control.nmpc_velocity]\naccel_weight = nan",
     ("pipeline.control.nmpc_velocity.accel_weight", "finite")),
    ("[pipeline.control.nmpc_velocity]\naccel_weight = -1.0",
     ("pipeline.control.nmpc_velocity.accel_weight", "[0, 1e4]")),
    ("[pipeline.control.nmpc_position]\nq_x = 1e300", ("pipeline.control.nmpc_position.q_x", "[0, 1e4]")),
    ("[pipeline.control.stabilized_feedback]\nk1 = 0.0", ("pipeline.control.stabilized_feedback.k1", "(0, 100]")),
    ("[pipeline.control]\nmax_iter = 1000000000", ("pipeline.control.max_iter", "[1, 1000]")),
    ("[pipeline.control]\nhorizon = 100000", ("pipeline.control.horizon", "[1, 100]")),
    ("[crowd]\ncount = 100000", ("crowd.count", "[0, 1000]")),
    ("[crowd]\ndensity_ppsm = 50.0", ("crowd.density_ppsm", "[0, 10]")),
    ("[crowd]\nlayout = 'random_crossing'\nregion = [-2.0, -2.0, 2.0, 2.0]\ndensity_ppsm = 5.0",
     ("crowd.density_ppsm", "do not fit", "at most")),
    ("[crowd]\nlayout = 'circle_crossing'\ncount = 900", ("crowd.count", "do not fit")),
])
def test_inputs_that_hung_are_refused_at_load_time(tmp_path, capsys, extra, needles):
    err = _run_bad(tmp_path, capsys, GOOD + "\n" + extra + "\n")
    for n in needles:
        assert n in err, (n, err)


def test_a_crowd_that_cannot_be_placed_fails_fast_with_exit_2(tmp_path, capsys):
    # Within the capacity bound, but the robot's clear zone covers the region: the spawner stops
    # after a bounded number of draws; the run exits 2 naming the key, before writing anything.
    err = _run_bad(tmp_path, capsys, GOOD + "\n[crowd]\nlayout = 'random_crossing'\ncount = 3\n"
                   "region = [-1.0, -1.0, 1.0, 1.0]\nrobot_start = [0.0, 0.0]\nclear_radius_m = 5.0\n")
    assert "crowd.count" in err and "could only place 0 of 3" in err


def test_the_nmpc_refuses_a_non_finite_weight_it_would_bake_into_its_problem():
    with pytest.raises(ValueError, match="accel_weight"):
        NmpcProblem("velocity", 5, 0.05, accel_weight=math.nan)


def test_a_non_finite_solver_input_is_refused_before_the_solver_runs():
    with pytest.raises(ValueError, match="non-finite solver input"):
        NmpcProblem("velocity", 5, 0.05).solve(np.zeros(5), math.nan, np.zeros(2), np.ones(5))


def test_the_guard_turns_a_non_finite_input_into_a_finite_fallback_or_brake():
    ctl = make_controller(ControlConfig(horizon=5))
    state = RobotState(t_s=0.0, pose=np.zeros(3), twist=np.array([0.5, 0.0]))
    plan = PlannerOutput(xi_dot=np.array([0.4, 0.0]), attractor=np.array([1.0, 0.0]))
    assert ctl.step(state, plan, 0.0).status == CommandStatus.OK
    bad = PlannerOutput(xi_dot=np.array([math.nan, 0.0]), attractor=np.zeros(2))
    statuses = []
    for k in range(1, 30):  # the shifted previous plan while it lasts, then the brake
        cmd = ctl.step(state, bad, 0.05 * k)
        assert math.isfinite(cmd.v_mps) and math.isfinite(cmd.omega_radps)
        statuses.append(cmd.status)
    assert set(statuses) <= {CommandStatus.FALLBACK, CommandStatus.BRAKE}
    assert statuses[-1] == CommandStatus.BRAKE


# --------------------------------------------------------------- 3. the brake with bad limits
def test_non_finite_limits_are_refused_at_load_time(tmp_path, capsys):
    err = _run_bad(tmp_path, capsys, GOOD + "\n[robot]\nv_max_mps = nan\n")
    assert "robot.v_max_mps" in err and "finite" in err


@pytest.mark.parametrize("field", ["v_max_mps", "v_min_mps", "omega_max_radps", "accel_max_mps2"])
def test_robot_limits_refuse_nan(field):
    with pytest.raises(ValueError, match="RobotLimits"):
        RobotLimits(**{field: math.nan})


@pytest.mark.parametrize("field", ["v_max_mps", "omega_max_radps", "accel_max_mps2",
                                   "ang_accel_max_radps2"])
def test_the_brake_is_finite_whatever_the_limits(field):
    lim = RobotLimits()
    object.__setattr__(lim, field, math.nan)  # what validation forbids, forced
    for prev in ((1.0, 2.0), (math.nan, math.inf), (-1.0, -2.0)):
        cmd = Command.brake(*prev, dt_s=0.05, limits=lim)
        assert math.isfinite(cmd.v_mps) and math.isfinite(cmd.omega_radps), (field, prev, cmd)
        assert abs(cmd.v_mps) <= abs(np.nan_to_num(prev[0])) + 1e-12


# --------------------------------------------------------------- 4. escapes from folders
@pytest.mark.parametrize("name", ["../x", "..", "/tmp/abs_name", "a/b", ".hidden", "x" * 65, ""])
def test_a_scenario_name_must_be_one_file_name_component(tmp_path, capsys, name):
    err = _run_bad(tmp_path, capsys, f"name = {json.dumps(name)}\n" + GOOD.replace('name = "ok"\n', ""))
    assert "name: expected 1-64 characters" in err, err
    assert _files(tmp_path) == [tmp_path / "bad.toml"]  # nothing beside the file either


@pytest.mark.parametrize("dataset", ["../../x", "/etc/passwd", "..", "zara1/../eth", "eth.txt"])
def test_a_replay_dataset_must_be_a_shipped_name(tmp_path, capsys, dataset):
    err = _run_bad(tmp_path, capsys, GOOD + f"\n[crowd]\nmodel = 'replay'\ndataset = {json.dumps(dataset)}\n")
    assert "crowd.dataset" in err, err


def test_a_malformed_replay_file_is_bad_input(tmp_path, capsys, monkeypatch):
    import sim.crowd.replay as replay

    data = tmp_path / "data"
    data.mkdir()
    (data / "broken.txt").write_text("1\t2\tthree\n")
    monkeypatch.setattr(replay, "DATA_DIR", data)
    err = _run_bad(tmp_path, capsys, GOOD + "\n[crowd]\nmodel = 'replay'\ndataset = 'broken'\n")
    assert "crowd.dataset" in err, err


# --------------------------------------------------------------- 8. strict JSON
def test_json_files_are_strict_with_non_finite_numbers_as_null(tmp_path):
    doc = {"a": math.nan, "b": [math.inf, -math.inf, 1.5], "c": np.float64("nan"),
           "d": np.array([1.0, np.nan]), "e": (np.int64(3),)}
    atomic_write_json(tmp_path / "x.json", doc)

    def refuse(c):
        raise AssertionError(f"non-strict constant {c}")

    back = json.loads((tmp_path / "x.json").read_text(), parse_constant=refuse)
    assert back == {"a": None, "b": [None, None, 1.5], "c": None, "d": [1.0, None], "e": [3]}
    with pytest.raises(TypeError):
        dumps_json({"f": object()})


def test_no_module_writes_json_but_through_the_strict_writer():
    # experiments/io.py is the one place JSON files are written (json.dumps elsewhere only builds
    # keys and cells, never a file's text).
    for path in (ROOT / "experiments").rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        if path.name == "io.py":
            continue
        assert "json.dump(" not in text, path
        assert "allow_nan=True" not in text, path
        for line in text.splitlines():
            if "json.dumps(" in line:
                assert "write" not in line, (path, line)


# --------------------------------------------------------------- 9. bad input that named no key
@pytest.mark.parametrize("extra,needles", [
    ("[robot]\nstart = [nan, 0.0, 0.0]", ("robot.start", "finite")),
    ("[robot]\nstart = [1e300, 0.0, 0.0]", ("robot.start", "[-10000, 10000]")),
    ("[target]\nstart = [1.0, 0.0]\nradius_m = 0.0", ("target.radius_m", "[0.01, 5]")),
    ("[target]\nstart = [1.0, 0.0]\nmotion = 'teleport'", ("target.motion", "static")),
    ("[target]\nstart = [1.0, 0.0]\nmotion = 'waypoints'", ("target.waypoints", "at least one")),
    ("[target]\nradius_m = 0.3", ("target.start", "required")),
    ("[[pedestrians]]\nstart = [1.0, 1.0]\nwaypoints = [[nan, 0.0]]", ("pedestrians[0].waypoints", "finite")),
    ("[[pedestrians]]\nstart = [1.0, 1.0]\nspeed_mps = 0.0", ("pedestrians[0].speed_mps", "(0, 10]")),
    ("[[pedestrians]]\nstart = [1.0, 1.0]\nname = '../p'", ("pedestrians[0].name", "unknown key")),
    ("[[obstacles]]\nname = 'a'\n[[obstacles]]\nname = 'a'\ncenter = [3.0, 3.0]",
     ("obstacles[1].name", "already taken")),
    ("[[obstacles]]\nname = 'footprint'", ("obstacles[0].name", "already taken")),
    ("[target]\nstart = [2.0, 0.0]\n[[pedestrians]]\nstart = [1.0, 1.0]\nis_target = true",
     ("pedestrians[0].is_target", "[target] table")),
    ("[[pedestrians]]\nstart = [1.0, 1.0]\nis_target = true\n"
     "[[pedestrians]]\nstart = [2.0, 1.0]\nis_target = true", ("pedestrians[1].is_target", "at most one")),
    ("[crowd]\nradius_m = nan", ("crowd.radius_m", "finite")),
    ("[crowd]\nregion = [0.0, 0.0, inf, 1.0]", ("crowd.region", "finite")),
    ("[crowd]\npreferred_speed_mps = 0.0", ("crowd.preferred_speed_mps", "[0.01, 10]")),
    ("[crowd]\nmodel = 'replay'\nreplace_pedestrian = 123456", ("crowd.replace_pedestrian", "person id")),
    ("[sim.physics]\ntimestep_s = 1e-300", ("sim.physics.timestep_s", "[0.0001, 0.02]")),
    ("[pipeline.planning]\ngain = 0.0", ("pipeline.planning.gain", "(0, 100]")),
    ("[pipeline.perception.kmeans]\nn_clusters = 0", ("pipeline.perception.kmeans.n_clusters", "[1, 100]")),
    ("[pipeline.perception]\ninitial_target_hint = [nan, 0.0]",
     ("pipeline.perception.initial_target_hint", "finite")),
    ("[pipeline.perception.target]\ninitial_target_hint = [1.0, 0.0]",
     ("pipeline.perception.target.initial_target_hint", "derived from pipeline.perception.initial_target_hint")),
    ("[pipeline.perception.tracker]\nvelocity_filter = 'linear_weight'",
     ("pipeline.perception.tracker.velocity_filter", "derived from pipeline.perception.velocity_filter")),
    ("[pipeline.planning]\nsafety_margin_m = 0.3",
     ("pipeline.planning.safety_margin_m", "derived from pipeline.perception.safety_margin_m")),
    ("[sim.people_detector]\nrate_hz = 0.0", ("sim.people_detector.rate_hz", "(0, 1000]")),
])
def test_bad_input_names_its_key_and_exits_2(tmp_path, capsys, extra, needles):
    err = _run_bad(tmp_path, capsys, GOOD + "\n" + extra + "\n")
    for n in needles:
        assert n in err, (n, err)


def test_a_negative_seed_on_the_command_line_is_the_key_seed(tmp_path, capsys):
    path = tmp_path / "ok.toml"
    path.write_text(GOOD)
    out = tmp_path / "runs"
    code = main(["run", str(path), "--out", str(out), "--quiet", "--seed", "-1"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert str(path) in err and "seed" in err and ">= 0" in err
    assert not out.exists()


def test_constructors_name_the_field_they_refuse_under_its_dotted_key(tmp_path, capsys):
    # A check across fields inside a table's own constructor, re-based on where the table sits.
    err = _run_bad(tmp_path, capsys, GOOD + "\n[[pedestrians]]\nstart = [1.0, 1.0]\n"
                   "[[pedestrians]]\nstart = [2.0, 2.0]\nmotion = 'waypoints'\n")
    assert "pedestrians[1].waypoints: at least one waypoint" in err, err


def test_specs_refuse_what_the_loader_refuses_when_built_directly():
    with pytest.raises(ValueError, match="waypoints"):
        PedestrianSpec(start=(0.0, 0.0), motion="waypoints")
    with pytest.raises(ValueError, match="start"):
        PedestrianSpec(start=(math.nan, 0.0))
    with pytest.raises(ValueError, match="robot.start"):
        RobotSpec(start=(0.0, math.inf, 0.0))
