"""Sweeps: spec validation, backends agree, resumability after a kill, failing cells recorded.

Kept small (1 s episodes, function cells that sleep): the whole file runs in well under 60 s.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from experiments.aggregate import read_csv_table
from experiments.schema import ScenarioError
from experiments.sweep import (
    WALL_CLOCK_KEYS,
    expand_cells,
    list_sweeps,
    load_sweep,
    parse_sweep,
    run_sweep,
)

ROOT = Path(__file__).resolve().parents[2]

SCENARIO = """
name = "sweep_short"
duration_s = 1.0
[robot]
start = [0.0, -0.5, 0.0]
[goal]
position = [10.0, 0.0]
[[obstacles]]
shape = "ellipse"
center = [2.0, 0.0]
semi_axes = [0.7, 0.3]
[pipeline]
perception_source = "ground_truth"
[pipeline.control]
controller = "go_to_goal"
[pipeline.planning]
attractor = "goal"
"""


# ----------------------------------------------------------------- function cells used by tests
def slow_cell(params, seed):
    """Sleeps, counts its executions in a marker file per cell, returns a few metrics."""
    marker = Path(params["dir"]) / f"ran_x{params['x']}_s{seed}"
    with open(marker, "a") as fh:
        fh.write(f"{os.getpid()}\n")
    time.sleep(float(params.get("sleep", 0.0)))
    if params["x"] == params.get("kill_on", -1):
        os.kill(os.getpid(), signal.SIGKILL)  # the worker process dies (segfault, OOM killer)
    if params["x"] == params.get("fail_on", -1):
        raise RuntimeError(f"cell x={params['x']} exploded on purpose")
    return {"value": params["x"] * 10 + seed, "nested": {"square": params["x"] ** 2}, "ok": True}


slow_cell.metric_names = ("value", "nested.square", "ok")


def _write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


def _function_spec(tmp: Path, xs, seeds, sleep=0.0, fail_on=-1, kill_on=-1) -> Path:
    marks = tmp / "marks"
    marks.mkdir(exist_ok=True)
    return _write(tmp, "fn.toml", f"""
        name = "fn"
        kind = "function"
        function = "tests.regression.test_sweep:slow_cell"
        seeds = {list(seeds)}
        [set]
        dir = "{marks}"
        sleep = {sleep}
        fail_on = {fail_on}
        kill_on = {kill_on}
        [grid]
        x = {list(xs)}
        [objective]
        terms = {{ value = 1.0 }}
        normalize = false
    """)


def _runs(tmp: Path) -> dict:
    return {p.name: len(p.read_text().split()) for p in (tmp / "marks").iterdir()}


def _episode_spec(tmp: Path) -> Path:
    _write(tmp, "short.toml", SCENARIO)
    return _write(tmp, "eps.toml", """
        name = "eps"
        scenarios = ["short.toml"]
        seeds = [0, 1]
        [grid]
        pipeline.control.go_to_goal.k_omega = [1.0, 2.5]
        pipeline.planning.max_speed_mps = [0.3, 0.5]
        [objective]
        terms = { "motion.distance_cost" = 1.0, "motion.derivative_cost" = 1.0 }
    """)


def _comparable(rows):
    """Table rows without wall-clock columns, keyed by cell id."""
    def keep(col):
        return not any(col == k or col.startswith(k + ".") for k in WALL_CLOCK_KEYS)
    return {r["id"]: {k: v for k, v in r.items() if keep(k)} for r in rows}


# ----------------------------------------------------------------- spec
def test_shipped_sweeps_validate_and_512_grid():
    shipped = list_sweeps()
    assert {"thesis_gain_grid", "thesis_gain_grid_closed_loop"} <= set(shipped)
    for name, path in shipped.items():
        assert expand_cells(load_sweep(path)), name
    cells = expand_cells(load_sweep(shipped["thesis_gain_grid"]))
    assert len(cells) == 512
    from pipeline.control.stabilized_feedback import GRID_VALUES

    k1 = sorted({c.params["k1"] for c in cells})
    assert k1 == list(GRID_VALUES)
    assert len({c.cell_id for c in cells}) == 512 and len({c.dirname for c in cells}) == 512


def test_validation_errors_name_file_and_key(tmp_path):
    _write(tmp_path, "short.toml", SCENARIO)
    bad_key = _write(tmp_path, "bad.toml", """
        scenarios = ["short.toml"]
        [grid]
        pipeline.control.horizn = [7, 15]
    """)
    with pytest.raises(ScenarioError, match=r"bad\.toml.*pipeline\.control\.horizn"):
        expand_cells(load_sweep(bad_key))
    bad_type = _write(tmp_path, "bad2.toml", """
        scenarios = ["short.toml"]
        [grid]
        duration_s = ["long"]
    """)
    with pytest.raises(ScenarioError, match=r"bad2\.toml.*duration_s"):
        expand_cells(load_sweep(bad_type))
    with pytest.raises(ScenarioError, match=r"x\.toml: grid\.k: expected a non-empty list"):
        parse_sweep({"scenarios": [str(tmp_path / "short.toml")], "grid": {"k": 3}}, "x.toml")
    with pytest.raises(ScenarioError, match=r"x\.toml: colour: unknown key"):
        parse_sweep({"colour": 1}, "x.toml")
    with pytest.raises(ScenarioError, match=r"scenarios\[0\]"):
        parse_sweep({"scenarios": ["no_such_scenario"]}, "x.toml")
    # the CLI turns it into exit code 2
    from experiments.cli import main

    assert main(["sweep", str(bad_key), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    # every grid value of every section is validated up front: nothing runs, nothing is written
    bad_late = _write(tmp_path, "bad3.toml", """
        scenarios = ["short.toml"]
        [grid]
        robot.v_max_mps = [0.5, 1.0]
        sim.people_detector.miss_rate = [0.1, 2.0]
    """)
    with pytest.raises(ScenarioError, match=r"bad3\.toml.*sim\.people_detector.*miss_rate"):
        expand_cells(load_sweep(bad_late))
    assert main(["sweep", str(bad_late), "--out", str(tmp_path / "o3"), "--quiet"]) == 2
    assert not (tmp_path / "o3").exists()


def test_cell_ids_deterministic(tmp_path):
    spec = load_sweep(_episode_spec(tmp_path))
    a, b = expand_cells(spec), expand_cells(spec)
    assert [c.cell_id for c in a] == [c.cell_id for c in b]
    assert len(a) == 8 and len({c.cell_id for c in a}) == 8
    assert "k_omega=2.5" in a[-1].dirname and a[-1].dirname.endswith(a[-1].cell_id)


def test_cases_list_and_array_index_keys(tmp_path):
    _write(tmp_path, "short.toml", SCENARIO)
    spec = load_sweep(_write(tmp_path, "cases.toml", """
        scenarios = ["short.toml"]
        seeds = 2
        [set]
        duration_s = 2.0
        [grid]
        obstacles.0.center = [[2.0, 0.0], [3.0, 0.5]]
        [[cases]]
        pipeline.control.controller = "go_to_goal"
        [[cases]]
        pipeline.control.controller = "stabilized_feedback"
        pipeline.control.stabilized_feedback.k1 = 3.0
    """))
    cells = expand_cells(spec)
    assert len(cells) == 2 * 2 * 2
    docs = [json.loads(c.payload_json)["doc"] for c in cells]
    assert {tuple(d["obstacles"][0]["center"]) for d in docs} == {(2.0, 0.0), (3.0, 0.5)}
    assert all(d["duration_s"] == 2.0 and d["pipeline"]["perception_source"] == "ground_truth" for d in docs)
    sf = [d for d in docs if d["pipeline"].get("control", {}).get("controller") == "stabilized_feedback"]
    assert len(sf) == 4 and all(d["pipeline"]["control"]["stabilized_feedback"]["k1"] == 3.0 for d in sf)
    bad = _write(tmp_path, "badidx.toml", """
        scenarios = ["short.toml"]
        [grid]
        obstacles.5.center = [[1.0, 1.0]]
    """)
    with pytest.raises(ScenarioError, match=r"badidx\.toml.*obstacles\.5\.center.*index"):
        expand_cells(load_sweep(bad))


# ----------------------------------------------------------------- backends
@pytest.fixture(scope="module")
def local_2x2x2(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("eps")
    spec = load_sweep(_episode_spec(tmp))
    res = run_sweep(spec, tmp / "local", backend="local", workers=2)
    return tmp, spec, res


def test_local_2x2x2_table(local_2x2x2):
    tmp, spec, res = local_2x2x2
    assert len(res.executed) == 8 and not res.failed
    rows = read_csv_table(res.out_dir / "results.csv")
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows)
    assert {"param.pipeline.control.go_to_goal.k_omega", "param.pipeline.planning.max_speed_mps",
            "motion.distance_cost", "compute.step_ms.p99"} <= set(rows[0])
    groups = read_csv_table(res.out_dir / "groups.csv")
    assert len(groups) == 4 and all(g["n"] == "2" for g in groups)
    assert {"motion.distance_cost.mean", "motion.distance_cost.std", "motion.distance_cost.ci95"} <= set(groups[0])
    best = json.loads((res.out_dir / "best.json").read_text())
    assert best["best"]["objective"] == min(g["objective"] for g in res.aggregate.groups)
    assert (res.out_dir / "summary.png").stat().st_size > 1000
    # the same cells run in-process give the same table (apart from wall-clock columns)
    inline = run_sweep(spec, tmp / "inline", backend="local", workers=0)
    assert _comparable(read_csv_table(inline.out_dir / "results.csv")) == _comparable(rows)


def test_ray_backend_same_table(local_2x2x2):
    tmp, spec, res = local_2x2x2
    ray_res = run_sweep(spec, tmp / "ray", backend="ray", workers=2)
    assert not ray_res.failed
    assert (_comparable(read_csv_table(ray_res.out_dir / "results.csv"))
            == _comparable(read_csv_table(res.out_dir / "results.csv")))


# ----------------------------------------------------------------- resumability and failures
def test_failing_cell_recorded_others_finish(tmp_path):
    spec = load_sweep(_function_spec(tmp_path, xs=[0, 1, 2, 3], seeds=[0], fail_on=2))
    res = run_sweep(spec, tmp_path / "out", workers=2)
    assert len(res.failed) == 1
    rows = {r["param.x"]: r for r in read_csv_table(res.out_dir / "results.csv")}
    assert rows["2"]["status"] == "failed" and "exploded on purpose" in rows["2"]["error"]
    assert all(rows[x]["status"] == "ok" for x in ("0", "1", "3"))
    assert rows["3"]["value"] == "30" and rows["3"]["nested.square"] == "9"
    failed_dir = res.out_dir / "cells" / rows["2"]["dir"]
    assert "RuntimeError" in (failed_dir / "traceback.txt").read_text()
    assert json.loads((failed_dir / "cell.json").read_text())["status"] == "failed"
    assert "FAILED" in (res.out_dir / "summary.txt").read_text()
    # a re-run retries only the failed cell (it fails again: attempt 2)
    res2 = run_sweep(spec, tmp_path / "out", workers=0)
    assert len(res2.executed) == 1 and len(res2.skipped) == 3
    assert json.loads((failed_dir / "cell.json").read_text())["attempt"] == 2
    assert _runs(tmp_path)["ran_x2_s0"] == 2 and _runs(tmp_path)["ran_x0_s0"] == 1


def test_cell_killing_its_worker_is_recorded_others_finish(tmp_path):
    spec = load_sweep(_function_spec(tmp_path, xs=[0, 1, 2, 3], seeds=[0], kill_on=1))
    res = run_sweep(spec, tmp_path / "out", workers=2)
    rows = {r["param.x"]: r for r in read_csv_table(res.out_dir / "results.csv")}
    assert rows["1"]["status"] == "failed" and "worker process died" in rows["1"]["error"]
    assert all(rows[x]["status"] == "ok" for x in ("0", "2", "3"))
    assert _runs(tmp_path)["ran_x1_s0"] == 2  # retried once after the first crash


def test_killed_sweep_resumes_only_missing_cells(tmp_path):
    spec_path = _function_spec(tmp_path, xs=list(range(6)), seeds=[0, 1], sleep=0.4)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen(
        [sys.executable, "-m", "experiments.cli", "sweep", str(spec_path), "--out", str(out),
         "--workers", "2", "--quiet"],
        cwd=ROOT, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cells_dir = out / "cells"
    deadline = time.monotonic() + 40
    try:
        while time.monotonic() < deadline:
            done = list(cells_dir.glob("[!.]*/cell.json")) if cells_dir.is_dir() else []
            if len(done) >= 3:
                break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # driver and workers, mid-sweep
        proc.wait()
    finished = {p.parent.name: p.stat().st_mtime_ns for p in cells_dir.glob("[!.]*/cell.json")}
    assert 3 <= len(finished) < 12, "the sweep was not interrupted midway"
    runs_before = sum(_runs(tmp_path).values())
    res = run_sweep(load_sweep(spec_path), out, workers=2)
    assert not res.failed and len(res.cells) == 12
    assert len(res.skipped) == len(finished) and len(res.executed) == 12 - len(finished)
    for name, mtime in finished.items():  # finished cells untouched
        assert (cells_dir / name / "cell.json").stat().st_mtime_ns == mtime
    runs = _runs(tmp_path)
    assert len(runs) == 12
    # every cell ran exactly once, except those in flight when killed (ran at most twice)
    assert sum(runs.values()) - runs_before == len(res.executed)
    assert not list(cells_dir.glob(".tmp-*"))
    # and a third run has nothing to do
    assert len(run_sweep(load_sweep(spec_path), out, workers=2).executed) == 0
