"""`qolo metrics TRAJECTORY`: a simulated run exported to the recording schema and scored again
gives its metrics.json's values, and bad recordings are refused by the bad-input contract."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict

import numpy as np
import pytest

from experiments.cli import main
from experiments.trajectory_metrics import UNAVAILABLE, load_recording, score_recording

# Keys that name the run rather than measure it.
_NOT_METRICS = ("scenario", "seed", "source", "unavailable")


def _flat(d: Dict[str, Any], prefix: str = "") -> Dict[str, Any]:
    out: Dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _unavailable(key: str) -> bool:
    return any(key == u or key.startswith(u + ".") for u in UNAVAILABLE)


@pytest.fixture(scope="module",
                params=["demo_crowd_follow", "crowd_circle_crossing", "crowd_replay_zara1"])
def scored(request, tmp_path_factory):
    """A 5 s `qolo run` of a following scenario, a crowd with a goal and a replayed crowd (people
    appear and leave), exported and scored by the CLI."""
    root = tmp_path_factory.mktemp(request.param)
    assert main(["run", request.param, "--set", "duration_s=5", "--no-rerun", "--quiet",
                 "--out", str(root / "runs")]) == 0
    (run,) = (root / "runs" / request.param).iterdir()
    rec = root / "recording.npz"
    assert main(["metrics", str(run), "--export", str(rec)]) == 0
    out = root / "scored.json"
    assert main(["metrics", str(rec), "--out", str(out)]) == 0
    return (json.loads((run / "metrics.json").read_text()), json.loads(out.read_text()), rec)


def test_exported_run_scores_identically_on_every_metric_without_the_simulator(scored):
    sim, rec, _ = scored
    a, b = _flat(sim), _flat(rec)
    compared = [k for k in a if not _unavailable(k) and k not in _NOT_METRICS]
    assert len(compared) > 60  # the following, motion, social and nav sections are all there
    assert {k: a[k] for k in compared} == {k: b.get(k, "missing") for k in compared}
    assert not [k for k in b if k not in a and not _unavailable(k) and k not in _NOT_METRICS]


def test_metrics_needing_the_simulator_are_null_and_named(scored):
    _, rec, _ = scored
    assert rec["unavailable"] == list(UNAVAILABLE)
    for key in ("success", "collisions", "max_contact_force_n", "compute", "solver_failures",
                "min_clearance_obstacles_m", "counterfactual", "nav.outcome"):
        assert key in rec["unavailable"]
        node = rec
        for part in key.split("."):
            node = node[part]
        assert node is None


def _write_csv_folder(rec_path: Path, folder: Path) -> None:
    """The recording as the schema's CSV folder (floats in repr: exact round trip)."""
    r = load_recording(rec_path)
    folder.mkdir()
    lines = ["t,x,y,theta,v,omega,v_measured,omega_measured"]
    for k in range(r.t.size):
        row = [r.t[k], *r.pose[k], *r.command[k], *r.twist[k]]
        lines.append(",".join(repr(float(x)) for x in row))
    (folder / "robot.csv").write_text("\n".join(lines) + "\n")
    lines = ["t,id,x,y,radius,vx,vy"]
    for k in range(r.t.size):
        for i, pid in enumerate(r.people_id):
            if np.isfinite(r.people[k, i]).all():
                row = [r.t[k], *r.people[k, i], r.people_radius[i], *r.people_velocity[k, i]]
                lines.append(",".join([repr(float(row[0])), str(int(pid))]
                                      + [repr(float(x)) for x in row[1:]]))
    (folder / "people.csv").write_text("\n".join(lines) + "\n")
    task = [f"dt = {float(r.dt_s)!r}"]
    if r.target_id is not None:
        task.append(f"target_id = {r.target_id}")
    if r.goal is not None:
        task += [f"goal = [{float(r.goal[0])!r}, {float(r.goal[1])!r}]",
                 f"goal_tolerance_m = {float(r.goal_tolerance_m)!r}"]
    (folder / "task.toml").write_text("\n".join(task) + "\n")


def test_csv_folder_scores_like_the_npz(scored, tmp_path):
    _, from_npz, rec = scored
    folder = tmp_path / "csv"
    _write_csv_folder(rec, folder)
    from_csv = score_recording(load_recording(folder), name=rec.stem)
    from_csv.pop("source")
    from_npz = dict(from_npz)
    from_npz.pop("source")
    assert json.loads(json.dumps(from_csv)) == from_npz  # people present at no step are no column


def _npz(path: Path, **arrays) -> Path:
    base = {"t": np.arange(5) * 0.05, "pose": np.zeros((5, 3)), "command": np.zeros((5, 2)),
            "people": np.full((5, 1, 2), 3.0)}
    base.update(arrays)
    np.savez(path, **{k: v for k, v in base.items() if v is not None})
    return path


@pytest.mark.parametrize("arrays, named", [
    ({"pose": None}, "pose: required array missing"),
    ({"pose": np.full((5, 3), np.nan)}, "pose: non-finite value at index (0, 0)"),
    ({"command": np.zeros((4, 2))}, "command: expected shape (5, 2)"),
    ({"t": np.array([0.0, 0.05, 0.05, 0.1, 0.15])}, "t: not strictly increasing"),
    ({"people": np.array([[[1.0, np.nan]]] * 5)}, "people: step 0, person 0: one coordinate"),
    ({"target_id": np.array(7)}, "target_id: 7 is not one of people_id"),
])
def test_bad_npz_recording_is_refused_with_one_line_naming_file_and_array(tmp_path, capsys,
                                                                          arrays, named):
    path = _npz(tmp_path / "bad.npz", **arrays)
    out = tmp_path / "out.json"
    assert main(["metrics", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and named in err
    assert not out.exists()


def test_bad_csv_column_is_refused_with_file_line_and_column(tmp_path, capsys):
    folder = tmp_path / "rec"
    folder.mkdir()
    (folder / "robot.csv").write_text("t,x,y,theta,v,omega\n0,0,0,0,0,0\n0.05,0,nan,0,0,0\n")
    out = tmp_path / "out.json"
    assert main(["metrics", str(folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "robot.csv: y: line 3" in err
    assert not out.exists()


def test_people_time_not_in_robot_csv_is_refused(tmp_path, capsys):
    folder = tmp_path / "rec"
    folder.mkdir()
    (folder / "robot.csv").write_text("t,x,y,theta,v,omega\n0,0,0,0,0,0\n0.05,0,0,0,0,0\n")
    (folder / "people.csv").write_text("t,id,x,y\n0.07,1,2,2\n")
    assert main(["metrics", str(folder)]) == 2
    assert "people.csv: t: line 2" in capsys.readouterr().err


def test_only_metrics_thresholds_can_be_set(tmp_path, capsys):
    path = _npz(tmp_path / "ok.npz")
    assert main(["metrics", str(path), "--set", "robot.v_max_mps=0.4"]) == 2
    assert "robot.v_max_mps: only metrics.KEY" in capsys.readouterr().err
    assert main(["metrics", str(path), "--set", "metrics.band_m=-1"]) == 2
    assert "metrics.band_m" in capsys.readouterr().err


def test_band_threshold_set_on_the_command_line_changes_the_band_share(tmp_path, capsys):
    # The robot stands 1 m beside a static target whose following point is 1 m to its left.
    t = np.arange(20) * 0.05
    people = np.tile([[[0.0, -1.0]]], (20, 1, 1))  # following point = (0, 0) ... robot at (0.5, 0)
    path = _npz(tmp_path / "f.npz", t=t, pose=np.tile([0.5, 0.0, 0.0], (20, 1)),
                command=np.zeros((20, 2)), people=people, target_id=np.array(0))
    for band, share in (("0.75", 1.0), ("0.25", 0.0)):
        assert main(["metrics", str(path), "--set", f"metrics.band_m={band}"]) == 0
        assert json.loads(capsys.readouterr().out)["target"]["band_share"] == share


_ROBOT = "t,x,y,theta,v,omega\n0,0,0,0,0,0\n0.05,0,0,0,0,0\n"


@pytest.mark.parametrize("files, named", [
    ({"robot.csv": "t,x,y,theta,v,omega\n", "people.csv": "t,id,x,y\n"}, "robot.csv: t: no time steps"),
    ({"robot.csv": _ROBOT, "people.csv": "t,id,x,y\n0,1,2,2\n0,1,2,3\n"},
     "people.csv: t, id: a person has two rows at one time"),
    ({"robot.csv": _ROBOT, "task.toml": "goal = [1]\n"}, "task.toml: goal: expected shape (2,)"),
    ({"robot.csv": _ROBOT, "people.csv": "t,id,x,y\n0,1,2,2\n", "task.toml": "target_id = 3\n"},
     "task.toml: target_id: 3 is not one of people_id"),
    ({"robot.csv": _ROBOT, "task.toml": "goals = [1, 2]\n"}, "task.toml: goals: unknown key"),
    ({"people.csv": "t,id,x,y\n"}, "robot.csv: required file missing"),
])
def test_bad_csv_folder_names_the_file_it_came_from(tmp_path, capsys, files, named):
    folder = tmp_path / "rec"
    folder.mkdir()
    for name, text in files.items():
        (folder / name).write_text(text)
    out = tmp_path / "out.json"
    assert main(["metrics", str(folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err
    assert not out.exists()


def test_export_of_a_folder_that_is_no_run_is_refused(tmp_path, capsys):
    dest = tmp_path / "rec.npz"
    assert main(["metrics", str(tmp_path), "--export", str(dest)]) == 2
    assert "config.toml: missing (expected a run folder" in capsys.readouterr().err
    assert not dest.exists()
