"""Sweep integrity: finished cells are verified before they are trusted, a mean over fewer seeds
is never silent, one driver per sweep folder, workers die with their driver, bad numbers and
bad grid keys are refused before anything is written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.aggregate import read_csv_table
from experiments.cli import main
from experiments.io import FolderLock
from experiments.sweep import load_sweep, run_sweep
from tests.regression.test_sweep import SCENARIO, _function_spec, _runs, _write

ROOT = Path(__file__).resolve().parents[2]


def seed_flaky_cell(params, seed):
    """Fails for one seed only: its group ends with fewer finished seeds than asked for."""
    if seed == params.get("fail_seed", -1) and params["x"] == params.get("fail_x", -1):
        raise RuntimeError("this seed fails on purpose")
    return {"value": float(params["x"]) + 0.1 * seed}


seed_flaky_cell.metric_names = ("value",)


def held_cell(params, seed):
    """Records its pid, then computes for as long as the ``hold`` file exists (at most 120 s)."""
    marker = Path(params["marks"]) / f"x{params['x']}"
    with open(marker, "a") as fh:
        fh.write(f"{os.getpid()}\n")
    t0 = time.monotonic()
    while Path(params["hold"]).exists() and time.monotonic() - t0 < 120:
        time.sleep(0.05)
    return {"value": params["x"]}


def _cell_dirs(out: Path) -> dict:
    return {json.loads((d / "cell.json").read_text())["seed"] * 10
            + json.loads((d / "cell.json").read_text())["params"]["x"]: d
            for d in (out / "cells").iterdir() if not d.name.startswith(".")}


def test_corrupted_finished_cells_are_recomputed(tmp_path):
    spec = load_sweep(_function_spec(tmp_path, xs=[0, 1, 2, 3], seeds=[0]))
    out = tmp_path / "out"
    assert not run_sweep(spec, out, workers=0).failed
    cells = _cell_dirs(out)
    (cells[0] / "metrics.json").write_text('{"value": ')  # truncated
    (cells[1] / "metrics.json").write_text('{"value": 999, "nested": {"square": 1}, "ok": true}')
    meta = json.loads((cells[2] / "cell.json").read_text())
    meta["seed"] = 7  # a cell.json that does not describe this cell
    (cells[2] / "cell.json").write_text(json.dumps(meta))
    res = run_sweep(spec, out, workers=0)
    assert len(res.executed) == 3 and len(res.skipped) == 1 and not res.failed
    assert _runs(tmp_path) == {"ran_x0_s0": 2, "ran_x1_s0": 2, "ran_x2_s0": 2, "ran_x3_s0": 1}
    rows = {r["param.x"]: r for r in read_csv_table(out / "results.csv")}
    assert rows["1"]["value"] == "10" and all(r["status"] == "ok" for r in rows.values())


def test_cell_corrupted_after_the_run_is_not_averaged(tmp_path):
    spec = load_sweep(_function_spec(tmp_path, xs=[0], seeds=[0, 1]))
    out = tmp_path / "out"
    run_sweep(spec, out, workers=0)
    from experiments.aggregate import aggregate_sweep
    from experiments.sweep import expand_cells

    (_cell_dirs(out)[10] / "metrics.json").write_text('{"value": 1e9}')
    agg = aggregate_sweep(spec, expand_cells(spec), out)
    (group,) = agg.groups
    assert group["n"] == 1 and group["n_expected"] == 2 and group["complete"] is False
    assert group["value.mean"] == 0.0  # the tampered value is not in the mean
    assert any(r["status"] == "corrupt" for r in agg.results)


def test_mean_over_fewer_seeds_is_marked_and_excluded_from_best(tmp_path):
    _write(tmp_path, "flaky.toml", """
        name = "flaky"
        kind = "function"
        function = "tests.regression.test_sweep_integrity:seed_flaky_cell"
        seeds = [0, 1, 2]
        [set]
        fail_seed = 1
        fail_x = 0
        [grid]
        x = [0, 5]
        [objective]
        terms = { value = 1.0 }
        normalize = false
    """)
    res = run_sweep(load_sweep(tmp_path / "flaky.toml"), tmp_path / "out", workers=0)
    groups = {g["param.x"]: g for g in read_csv_table(tmp_path / "out" / "groups.csv")}
    assert (groups["0"]["n"], groups["0"]["n_expected"], groups["0"]["complete"]) == ("2", "3", "False")
    assert (groups["5"]["n"], groups["5"]["complete"]) == ("3", "True")
    # x = 0 has the lower mean, but over 2 of 3 seeds: the best is the complete group
    best = json.loads((tmp_path / "out" / "best.json").read_text())
    assert best["best"]["param.x"] == 5
    summary = (tmp_path / "out" / "summary.txt").read_text()
    assert "x=0 [n=2 of 3 seeds, 1 failed: INCOMPLETE]" in summary
    assert "x=5 [n=3 of 3 seeds]" in summary and "incomplete         1 groups" in summary
    assert len(res.failed) == 1


def test_second_driver_on_a_sweep_folder_is_refused(tmp_path, capsys):
    spec_path = _function_spec(tmp_path, xs=[0, 1], seeds=[0])
    out = tmp_path / "out"
    with FolderLock(out / "sweep"):
        assert main(["sweep", str(spec_path), "--out", str(out), "--quiet", "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "another process" in err[0]
    assert sorted(p.name for p in out.iterdir()) == []  # nothing written, lock released
    assert not (tmp_path / "marks").exists() or not list((tmp_path / "marks").iterdir())


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_workers_die_with_a_killed_driver(tmp_path):
    marks, hold = tmp_path / "marks", tmp_path / "hold"
    marks.mkdir()
    hold.write_text("cells compute while this file exists")
    spec_path = _write(tmp_path, "held.toml", f"""
        name = "held"
        kind = "function"
        function = "tests.regression.test_sweep_integrity:held_cell"
        [set]
        marks = "{marks}"
        hold = "{hold}"
        [grid]
        x = [0, 1, 2, 3]
    """)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    driver = subprocess.Popen(
        [sys.executable, "-m", "experiments.cli", "sweep", str(spec_path), "--out", str(out),
         "--workers", "2", "--quiet"], cwd=ROOT, env=env, start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(marks.iterdir())) < 2:
        time.sleep(0.05)
    workers = [int(p.read_text().split()[0]) for p in marks.iterdir()]
    assert len(workers) == 2, "the workers did not start their cells"
    os.kill(driver.pid, signal.SIGKILL)  # the driver only: its workers are not signalled
    driver.wait()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.05)
    assert not any(_alive(p) for p in workers), "orphan workers kept computing"
    hold.unlink()  # an orphan, had one survived, would now finish its cell beside the re-run
    res = run_sweep(load_sweep(spec_path), out, workers=0)
    assert len(res.executed) == 4 and not res.failed
    runs = {p.name: len(p.read_text().split()) for p in marks.iterdir()}
    assert sum(runs.values()) == 6 and all(n <= 2 for n in runs.values())  # 2 in flight ran twice


@pytest.mark.parametrize("grid, key", [
    ("faults.lidar_dropout = [[{ start_s = 0.0, duration_s = 1.0, colour = 1 }]]", "colour"),
    ("faults.lidar_dropout = [[{ start_s = 0.0, duration_s = -1.0 }]]", "duration_s"),
    ("faults.no_such_kind = [[{ start_s = 0.0 }]]", "no_such_kind"),
    ("sim.people_detector.miss_rate = [0.1, 2.0]", "miss_rate"),
    ("sim.people_detector.colour = [1]", "colour"),
])
def test_fault_and_detector_grid_keys_are_checked_before_any_cell(tmp_path, capsys, grid, key):
    _write(tmp_path, "short.toml", SCENARIO)
    spec = _write(tmp_path, "bad.toml", f"""
        scenarios = ["short.toml"]
        seeds = [0]
        [grid]
        robot.v_max_mps = [0.5, 1.0]
        {grid}
    """)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet", "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and key in err[0], err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("body, key", [
    ("[set]\nrobot.v_max_mps = nan", "set.robot.v_max_mps"),
    ("[grid]\nrobot.v_max_mps = [0.5, inf]", "grid.robot.v_max_mps[1]"),
    ("[grid]\nrobot.v_max_mps = { linspace = [0.1, nan, 3] }", "grid.robot.v_max_mps.linspace[1]"),
    ("[[cases]]\nrobot.v_max_mps = -inf", "cases[0].robot.v_max_mps"),
    ("[objective]\nterms = { success = nan }", "objective.terms.success"),
    ("[grid]\nrobot.v_max_mps = { linspace = [-1e308, 1e308, 3] }", "grid.robot.v_max_mps"),
    ("[grid]\nrobot.v_max_mps = { arange = [0.0, 1.0, 1e-300] }", "grid.robot.v_max_mps"),
    ("[grid]\nrobot.v_max_mps = { linspace = [0.1, 0.2, 1000000000] }", "grid.robot.v_max_mps"),
    ("[grid]\nrobot.v_max_mps = { arange = [1.0, 0.0, 0.1] }", "grid.robot.v_max_mps"),
])
def test_non_finite_and_huge_numbers_are_bad_input(tmp_path, capsys, body, key):
    _write(tmp_path, "short.toml", SCENARIO)
    spec = tmp_path / "bad.toml"
    spec.write_text('scenarios = ["short.toml"]\nseeds = [0]\n' + body + "\n", encoding="utf-8")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet", "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"qolo: error: {spec}: {key}"), err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("head, key", [
    ("seeds = 1000000000000", "seeds"),
    ('name = ".."\nseeds = [0]', "name"),
    ('name = ".hidden"\nseeds = [0]', "name"),
    ("seeds = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]\n[grid]\nrobot.mass_kg = { linspace = [50.0, 60.0, 20000] }",
     "grid"),
])
def test_specs_that_would_exhaust_memory_or_escape_are_bad_input(tmp_path, capsys, monkeypatch,
                                                                  head, key):
    monkeypatch.chdir(tmp_path)  # the default output folder is runs/sweeps/<name> from here
    _write(tmp_path, "short.toml", SCENARIO)
    spec = tmp_path / "bad.toml"
    spec.write_text('scenarios = ["short.toml"]\n' + head + "\n", encoding="utf-8")
    cwd_before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["sweep", str(spec), "--quiet", "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"qolo: error: {spec}: {key}"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == cwd_before


def test_error_quoting_a_line_break_stays_one_line(tmp_path, capsys):
    spec = tmp_path / "bad.toml"
    spec.write_text('scenarios = ["a\\u000bb\\nc"]\n', encoding="utf-8")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "scenarios[0]" in err and "\\x0b" in err


def test_strict_json_everywhere_in_a_sweep_folder(tmp_path):
    """best.json and sweep.json hold std = NaN (one seed) and the like as null."""
    spec = load_sweep(_function_spec(tmp_path, xs=[0, 1], seeds=[0]))
    run_sweep(spec, tmp_path / "out", workers=0)

    def refuse(c):
        raise ValueError(f"non-strict JSON constant {c}")

    files = list((tmp_path / "out").rglob("*.json"))
    assert len(files) >= 6
    for f in files:
        json.loads(f.read_text(), parse_constant=refuse)
    assert json.loads((tmp_path / "out" / "best.json").read_text())["best"]["value.std"] is None

