"""Soak: a dense crowd with every fault injector firing at random never crashes the loop, never
yields a NaN or out-of-limit command, does not grow memory without bound, and writes a complete
metrics.json.  The 10,000-step run is ``slow`` (``pytest -m slow tests/regression/test_soak.py``
or ``qolo soak``); a 300-step run is in the default suite."""

import json

import pytest

from experiments.cli import main
from experiments.soak import METRICS_KEYS, run_soak


def _check(rep, steps):
    assert rep["exceptions"] == []
    assert rep["steps"] == steps
    assert rep["nan_commands"] == 0 and rep["out_of_limit_commands"] == 0
    assert rep["metrics_missing_keys"] == []
    inj = rep["faults_injected_steps"]
    assert sum(inj.values()) > 0
    assert sum(rep["command_status"].values()) == steps
    assert rep["passed"]


def test_short_soak_and_cli(tmp_path, capsys):
    rep = run_soak(300, seed=1, out_dir=tmp_path / "short")
    _check(rep, 300)
    # within 300 steps (15 s) every periodic injector has fired at least once
    assert {"lidar_dropout", "nan_ranges", "range_spikes", "timestamp_jitter", "frozen_scan",
            "false_positives", "pose_jump", "solver", "deadline_overrun",
            "stage_exception"} <= {k for k, v in rep["faults_injected_steps"].items() if v > 0}
    m = json.loads((tmp_path / "short" / "metrics.json").read_text())
    assert set(METRICS_KEYS) <= set(m) and m["steps"] == 300
    assert m["faults"]["nonfinite_commands"] == 0
    on_disk = json.loads((tmp_path / "short" / "soak.json").read_text())
    assert on_disk["passed"] and on_disk["steps"] == 300
    # the CLI: exit 0, summary on stdout
    assert main(["soak", "--steps", "40", "--seed", "2", "--out", str(tmp_path / "cli")]) == 0
    out = capsys.readouterr().out
    assert "PASSED" in out and "NaN commands       0" in out
    assert (tmp_path / "cli" / "soak" / "2" / "metrics.json").is_file()


@pytest.mark.slow
def test_soak_10000_steps(tmp_path):
    rep = run_soak(10000, seed=0, out_dir=tmp_path / "soak")
    _check(rep, 10000)
    assert all(v > 0 for v in rep["faults_injected_steps"].values()), rep["faults_injected_steps"]
    # bounded memory: after warm-up RSS grows only with the stored per-step records
    assert rep["rss_growth_second_half_mb"] < 50.0, rep["rss_samples_mb"]
    assert rep["rss_end_mb"] - rep["rss_first_step_mb"] < 150.0
