"""`qolo figures` on every kind of folder: a sweep gets its summary figure, a regress folder one
per case, and a folder that is incomplete or not a run is refused in one line naming what is
missing (exit 2, nothing written)."""

from __future__ import annotations

import json
import shutil
import textwrap

import pytest

from experiments.cli import main
from experiments.sweep import load_sweep, run_sweep

SCENARIO = """
name = "figures_probe"
duration_s = 0.5
[robot]
start = [0.0, -0.5, 0.0]
[goal]
position = [10.0, 0.0]
[pipeline]
perception_source = "ground_truth"
[pipeline.control]
controller = "go_to_goal"
[pipeline.planning]
attractor = "goal"
"""


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    """A two-group episode sweep (not a gain grid), aggregated."""
    root = tmp_path_factory.mktemp("sweep")
    (root / "figures_probe.toml").write_text(SCENARIO, encoding="utf-8")
    (root / "speeds.toml").write_text(textwrap.dedent(f"""
        name = "speeds"
        scenarios = [{str(root / 'figures_probe.toml')!r}]
        seeds = [0]
        [grid]
        robot.v_max_mps = [0.4, 0.8]
        [objective]
        terms = {{ "motion.path_length_m" = -1.0, "min_clearance_m" = -1.0 }}
        [summary]
        metrics = ["motion.path_length_m", "min_clearance_m"]
    """), encoding="utf-8")
    res = run_sweep(load_sweep(root / "speeds.toml"), root / "out", backend="local", workers=0)
    assert not res.failed
    return res.out_dir


def _one_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_figures_of_a_sweep_draw_its_summary(sweep_dir, tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["figures", str(sweep_dir), "--out", str(out)]) == 0
    assert capsys.readouterr().out.split() == [str(out / "summary.png")]
    assert (out / "summary.png").read_bytes()[:4] == b"\x89PNG"


def test_figures_of_one_cell_of_a_sweep_are_run_figures(sweep_dir, tmp_path, capsys):
    cell = next(d for d in (sweep_dir / "cells").iterdir() if (d / "trajectory.npz").is_file())
    assert main(["figures", str(cell), "--out", str(tmp_path / "cell")]) == 0
    assert (tmp_path / "cell" / "run_scene.png").is_file()
    capsys.readouterr()


def test_figures_of_a_regress_folder_draw_one_summary_per_case(sweep_dir, tmp_path, capsys):
    reg = tmp_path / "regress"
    shutil.copytree(sweep_dir, reg / "runs" / "probe-case")
    (reg / "report.json").write_text(json.dumps({"rows": []}), encoding="utf-8")
    assert main(["figures", str(reg)]) == 0
    assert capsys.readouterr().out.split() == [str(reg / "figures" / "probe-case" / "summary.png")]


@pytest.mark.parametrize("damage,needle", [
    ("groups.csv", "no groups.csv"),
    ("results.csv", "not aggregated yet"),
])
def test_a_partial_sweep_is_refused_naming_what_finishes_it(sweep_dir, tmp_path, capsys, damage, needle):
    partial = tmp_path / "partial"
    shutil.copytree(sweep_dir, partial)
    (partial / damage).unlink()
    before = sorted(partial.rglob("*"))
    assert main(["figures", str(partial)]) == 2
    err = _one_error(capsys)
    assert needle in err and "qolo sweep" in err and str(partial) in err, err
    assert sorted(partial.rglob("*")) == before


def test_partial_run_folders_are_refused_in_one_line(sweep_dir, tmp_path, capsys):
    cell = next(d for d in (sweep_dir / "cells").iterdir() if (d / "trajectory.npz").is_file())
    run = tmp_path / "figures_probe" / "0"
    shutil.copytree(cell, run)
    (run / "config.toml").write_text(SCENARIO, encoding="utf-8")
    (run / "trajectory.npz").write_bytes(b"PK\x03\x04 cut short")
    assert main(["figures", str(run)]) == 2
    assert "trajectory.npz: unreadable" in _one_error(capsys)
    (run / "trajectory.npz").unlink()
    (run / "cell.json").unlink()
    assert main(["figures", str(run)]) == 2
    assert "incomplete run folder (no trajectory.npz)" in _one_error(capsys)
    assert main(["figures", str(tmp_path / "figures_probe")]) == 2  # the scenario's folder
    assert "give one of them" not in _one_error(capsys)  # its one run is incomplete: not listed
    shutil.copytree(cell, tmp_path / "figures_probe" / "1")
    assert main(["figures", str(tmp_path / "figures_probe")]) == 2
    err = _one_error(capsys)
    assert "a folder of 1 runs or sweeps (1)" in err and "give one of them" in err, err
    assert not list(tmp_path.rglob("figures"))


def test_docs_baselines_picture_is_the_summary_of_a_given_sweep(sweep_dir, tmp_path):
    from experiments.docs_images import BASELINES_PICTURE, baselines_picture
    from experiments.schema import ScenarioError

    assert baselines_picture(sweep_dir, tmp_path) == tmp_path / BASELINES_PICTURE
    assert (tmp_path / BASELINES_PICTURE).read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ScenarioError, match="groups.csv"):
        baselines_picture(tmp_path, tmp_path / "other")  # not a sweep: refused, nothing written
    assert not (tmp_path / "other").exists()
