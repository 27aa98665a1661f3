"""Bad configuration: one clear line naming file, key and allowed range; exit code 2; no output.

Extends tests/unit/test_scenario_schema.py: out-of-range values in every section, a replay crowd
whose dataset file is missing, and malformed ``[faults]`` tables.
"""

import pytest

from experiments.cli import main

GOOD = """
name = "ok"
duration_s = 0.2
[goal]
position = [1.0, 0.0]
"""


def _run_bad(tmp_path, capsys, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "runs"
    code = main(["run", str(path), "--out", str(out), "--quiet", "--no-rerun"])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert str(path) in err, err
    # nothing written half-way: no output file at all
    assert not out.exists() or not [p for p in out.rglob("*") if p.is_file()], list(out.rglob("*"))
    return err


@pytest.mark.parametrize(
    "extra,needles",
    [
        ("[pipeline.control]\nhorizon = -1", ("pipeline.control", "horizon", "[1, 100]")),
        ("[pipeline.control]\nhorizon = 0", ("pipeline.control", "horizon", "[1, 100]")),
        ("[pipeline.control]\ndt_s = 0.05", ("pipeline.control.dt_s", "sim.physics.control_dt_s")),
        ("[pipeline.control]\ndeadline_ms = 9", ("pipeline.control.deadline_ms", "pipeline.deadline_ms")),
        ("[pipeline.control.limits]\nv_max_mps = 1", ("pipeline.control.limits", "derived", "robot")),
        ("[pipeline.control.go_to_goal]\nk_omega = 'x'", ("pipeline.control.go_to_goal.k_omega", "number")),
        ("[pipeline.planning]\nattractor = 'moon'", ("pipeline.planning", "attractor", "side")),
        ("[pipeline]\npolicy = 'teleport'", ("pipeline.policy", "ds_mpc, orca, social_force, dwa")),
        ("[pipeline.policies.orca]\nresponsibility = 0", ("pipeline.policies.orca.responsibility", "(0, 1]")),
        ("[pipeline.policies.dwa]\nhorizon_s = 0.05", ("pipeline.policies.dwa", "sim_dt_s", "horizon_s")),
        ("[pipeline.planning]\nmax_speed_mps = nan", ("pipeline.planning.max_speed_mps", "finite")),
        ("[pipeline.perception.kmeans]\nn_clusters = 'ten'", ("pipeline.perception.kmeans.n_clusters", "integer")),
        ("[pipeline.control.nmpc_velocity]\ngain_set = 'x'", ("pipeline.control", "gain_set", "tuned")),
        ("[pipeline]\nblind_timeout_s = inf", ("pipeline.blind_timeout_s", "finite")),
        ("[sim.people_detector]\nmiss_rate = 2.0", ("sim.people_detector", "miss_rate", "[0, 1]")),
        ("[sim.people_detector]\nrate = 10", ("sim.people_detector.rate", "unknown key", "rate_hz")),
        ("[robot]\nv_max_mps = inf", ("robot.v_max_mps", "finite")),
        ("[robot]\nv_max_mps = 0.0", ("robot.v_max_mps", "(0, 10]")),
        ("[robot]\naccel_max_mps2 = -1.0", ("robot.accel_max_mps2", "(0, 50]")),
        ("[metrics]\nmax_jerk_mps3 = 1.0", ("metrics.max_jerk_mps3", "unknown key")),
        ("[metrics]\nlost_target_distance_m = 1.0", ("metrics.lost_target_distance_m", "unknown key")),
        ("[metrics]\nfollow_side = 'up'", ("metrics.follow_side", "left, right, behind")),
        ("[pipeline.control]\ncontroller = 'magic'", ("pipeline.control", "controller", "nmpc_velocity")),
        ("[pipeline.control]\nhorizont = 5", ("pipeline.control.horizont", "unknown key", "horizon")),
        ("[pipeline]\ndeadline_ms = 0", ("pipeline", "deadline_ms", "(0, 1e9]")),
        ("[pipeline]\nperception_source = 'radar'", ("pipeline", "perception_source", "lidar")),
        ("[pipeline.perception]\nmethod = 'magic'", ("pipeline.perception", "method", "segments")),
        ("[sim.lidar]\nbeams = 0", ("sim.lidar.beams", "[1, 8192]")),
        ("[sim.lidar]\nbeams = 100000", ("sim.lidar.beams", "[1, 8192]")),
        ("[sim.lidar]\nmax_range_m = -1.0", ("sim.lidar.max_range_m", "(0, 100]")),
        ("[sim.lidar]\ndropout_prob = 1.5", ("sim.lidar.dropout_prob", "[0, 1]")),
        ("[sim.physics]\ncontrol_dt_s = 0.0", ("sim.physics.control_dt_s", "(0, 1]")),
        ("[sim.noise]\ninput_frac = 2.0", ("sim.noise.input_frac", "[0, 1]")),
        ("[robot]\nmass_kg = 5.0", ("robot.mass_kg", "[20, 300]")),
        ("[render]\nfps = 0", ("render.fps", "[1, 120]")),
        ("[metrics]\nband_m = 0", ("metrics.band_m", "(0, 100]")),
        ("[sim]\nradar = 1", ("sim.radar", "unknown key", "lidar")),
    ],
)
def test_out_of_range_values_name_key_and_range(tmp_path, capsys, extra, needles):
    err = _run_bad(tmp_path, capsys, GOOD + "\n" + extra + "\n")
    for n in needles:
        assert n in err, (n, err)


@pytest.mark.parametrize("top,needles", [
    ("source = 'x'", ("source", "unknown key")),
    ("seed = -1", ("seed", ">= 0")),
    ("description = 3", ("description", "expected a string")),
])
def test_bad_top_level_keys(tmp_path, capsys, top, needles):
    err = _run_bad(tmp_path, capsys, top + "\n" + GOOD)
    for n in needles:
        assert n in err, (n, err)


def test_non_finite_duration_is_rejected(tmp_path, capsys):
    err = _run_bad(tmp_path, capsys, GOOD.replace("duration_s = 0.2", "duration_s = nan"))
    assert "duration_s" in err and "finite" in err


def test_duration_zero_names_range(tmp_path, capsys):
    err = _run_bad(tmp_path, capsys, GOOD.replace("duration_s = 0.2", "duration_s = 0"))
    assert "duration_s" in err and "(0, 86400]" in err


@pytest.mark.parametrize("text", [
    "name = 'x'\n[goal\nposition = [1, 0]\n",
    "name = 'x'\nname = 'y'\n",
    "name = \"unterminated\n",
    "\x00\x01binary",
])
def test_malformed_toml(tmp_path, capsys, text):
    err = _run_bad(tmp_path, capsys, text)
    assert "malformed TOML" in err or "UTF-8" in err


def test_not_utf8(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_bytes(b"name = '\xff\xfe'\n")
    assert main(["run", str(path), "--quiet"]) == 2
    assert "not a UTF-8 text file" in capsys.readouterr().err


def test_replay_crowd_with_missing_dataset_file(tmp_path, capsys):
    err = _run_bad(tmp_path, capsys, GOOD + "\n[crowd]\nmodel = 'replay'\ndataset = 'no_such_dataset'\n")
    assert "crowd.dataset" in err and "no_such_dataset.txt" in err
    assert "zara1" in err  # what is allowed


@pytest.mark.parametrize(
    "faults,needles",
    [
        ("[faults]\nfoo = 1", ("faults.foo", "unknown fault kind", "lidar_dropout")),
        ("[faults.lidar_dropout]\nstart = 1.0", ("faults.lidar_dropout.start", "unknown key", "start_s")),
        ("[faults.lidar_dropout]\nprobability = 1.5", ("faults.lidar_dropout", "probability", "[0, 1]")),
        ("[faults.lidar_dropout]\nsensors = ['top']", ("faults.lidar_dropout", "sensors", "'front', 'rear'")),
        ("[faults.lidar_dropout]\nsectors = [[1.0, -1.0]]", ("faults.lidar_dropout", "sectors", "lo < hi")),
        ("[faults.nan_ranges]\nfraction = 0", ("faults.nan_ranges", "fraction", "(0, 1]")),
        ("[faults.nan_ranges]\nvalue = 'zero'", ("faults.nan_ranges", "value", "'nan'")),
        ("[faults.solver]\nkind = 'slow'", ("faults.solver", "kind", "'fail'")),
        ("[faults.solver]\nstart_s = -1.0", ("faults.solver", "start_s", "[0, 1e6]")),
        ("[faults.deadline_overrun]\ndelay_ms = 0", ("faults.deadline_overrun", "delay_ms", "(0, 5000]")),
        ("[faults.stage_exception]\nstage = 'render'", ("faults.stage_exception", "stage", "'planning'")),
        ("[faults.frozen_scan]\nduration_s = 0", ("faults.frozen_scan", "duration_s", "(0, 1e9]")),
        ("[faults.pose_jump]\nperiod_s = 1.0\nduration_s = 2.0", ("faults.pose_jump", "duration_s", "period_s")),
        ("[faults.false_positives]\ncount = 0", ("faults.false_positives", "count", "[1, 1000]")),
        ("[faults.timestamp_jitter]\nstd_s = 'big'", ("faults.timestamp_jitter.std_s", "expected a number")),
        ("[faults]\nsolver = 3", ("faults.solver", "expected a table")),
    ],
)
def test_bad_faults_table(tmp_path, capsys, faults, needles):
    err = _run_bad(tmp_path, capsys, GOOD + "\n" + faults + "\n")
    for n in needles:
        assert n in err, (n, err)


def test_faults_not_a_table(tmp_path, capsys):
    err = _run_bad(tmp_path, capsys, "faults = 3\n" + GOOD)
    assert "faults: expected a table" in err


def test_faults_on_a_controller_without_hooks(tmp_path, capsys):
    err = _run_bad(tmp_path, capsys, GOOD + "\n[pipeline.control]\ncontroller = 'go_to_goal'\n"
                   "[faults.solver]\nkind = 'fail'\n")
    assert "faults.solver" in err and "fault-injection hooks" in err


@pytest.mark.parametrize("extra", [
    "[pipeline.control]\nhorizon = 0",
    "[sim.people_detector]\nmiss_rate = 2.0",
    "[faults.solver]\nkind = 'slow'",
    "[pipeline.perception]\nmethod = 'magic'",
])
def test_bad_sections_are_rejected_before_any_folder_exists(tmp_path, capsys, extra):
    _run_bad(tmp_path, capsys, GOOD + "\n" + extra + "\n")
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("assignment,needles", [
    ("robot.v_max_mps=-1", ("robot.v_max_mps", "(0, 10]")),
    ("robot.v_max_mps=fast", ("robot.v_max_mps", "expected a number")),
    ("pipeline.control.horizont=5", ("pipeline.control.horizont", "unknown key")),
    ("nonsense", ("expected KEY=VALUE",)),
])
def test_bad_set_override_names_key_and_range(tmp_path, capsys, assignment, needles):
    path = tmp_path / "ok.toml"
    path.write_text(GOOD)
    out = tmp_path / "runs"
    code = main(["run", str(path), "--out", str(out), "--quiet", "--no-rerun", "--set", assignment])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert str(path) in err
    for n in needles:
        assert n in err, (n, err)
    assert not out.exists()
