"""`qolo regress`: the gate passes on unchanged code, ignores a perturbation that only reshuffles
the noise, and fails on an injected behavioural regression (a mistuned DS saturation speed)."""

import json
import math

import pytest

from experiments.cli import main
from experiments.regress import DEFAULT_GATES, Gate, compare, load_suite, run_regress

SCENARIO = """
name = "regress_probe"
duration_s = 14.0
[robot]
start = [0.0, 0.0, 0.0]
[goal]
position = [4.5, 0.3]
[[obstacles]]
shape = "ellipse"
center = [2.2, -0.8]
semi_axes = [0.3, 0.5]
[sim.noise]
pose_std = [0.03, 0.03, 0.04]
input_frac = 0.05
[pipeline.planning]
attractor = "goal"
"""

SUITE = """
name = "probe"
seeds = 4
baseline = "probe.baseline.json"
[[cases]]
scenario = "probe.toml"
[gates."motion.path_length_m"]
better = "lower"
abs_margin = 0.3
"""


@pytest.fixture(scope="module")
def gated(tmp_path_factory):
    d = tmp_path_factory.mktemp("regress")
    (d / "probe.toml").write_text(SCENARIO)
    (d / "suite.toml").write_text(SUITE)
    suite = load_suite(str(d / "suite.toml"))
    run_regress(suite, d / "update", update=True, workers=0)
    return d, suite


def test_unchanged_code_passes_every_gate_exactly(gated):
    d, suite = gated
    res = run_regress(suite, d / "same", workers=0)
    assert res.rows and not res.regressions
    assert all(r.verdict == "pass" and r.diff_mean == 0.0 for r in res.rows)
    report = json.loads((d / "same" / "report.json").read_text())
    assert {r["metric"] for r in report["rows"]} >= {"success", "goal.time_to_goal_s", "collisions"}


def test_reshuffled_noise_is_not_a_regression(gated):
    # a different noise realisation moves every trajectory, as a library's round-off would
    d, suite = gated
    res = run_regress(suite, d / "noise", workers=0,
                      extra=[("sim.noise.pose_std", [0.031, 0.029, 0.041])])
    assert any(r.diff_mean != 0.0 for r in res.rows)
    assert not res.regressions, [r for r in res.rows if r.verdict != "pass"]


def test_injected_regression_fails_the_gate(gated, capsys):
    d, _ = gated
    code = main(["regress", str(d / "suite.toml"), "--out", str(d / "slow"), "--workers", "0",
                 "--quiet", "--set", "pipeline.planning.max_speed_mps=0.2"])
    out = capsys.readouterr().out
    assert code == 1
    rows = json.loads((d / "slow" / "report.json").read_text())["rows"]
    bad = {r["metric"] for r in rows if r["verdict"] == "regression"}
    assert "success" in bad, rows  # the goal is no longer reached in time
    assert "regression" in out and "| case | metric |" in out


def test_missing_baseline_is_bad_input_and_runs_nothing(tmp_path, capsys):
    (tmp_path / "probe.toml").write_text(SCENARIO)
    (tmp_path / "suite.toml").write_text(SUITE)
    assert main(["regress", str(tmp_path / "suite.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "--update" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_bad_suite_key_exits_2(tmp_path, capsys):
    (tmp_path / "probe.toml").write_text(SCENARIO)
    (tmp_path / "suite.toml").write_text(SUITE.replace("seeds = 4", "seeds = 4\nfoo = 1"))
    assert main(["regress", str(tmp_path / "suite.toml")]) == 2
    assert "foo" in capsys.readouterr().err


def test_paired_t_gate_on_constructed_values():
    g = Gate("m", "lower", abs_margin=0.1)
    base = {s: 1.0 + 0.05 * s for s in range(6)}
    # within the margin: pass, even though every seed got worse
    assert compare(g, "c", base, {s: v + 0.05 for s, v in base.items()}).verdict == "pass"
    # worse by more than δ on every seed: regression
    assert compare(g, "c", base, {s: v + 0.3 for s, v in base.items()}).verdict == "regression"
    # worse on average by more than δ but within the seed-to-seed spread: not significant
    noisy = {s: v + (0.3 if s % 2 else -0.2) for s, v in base.items()}
    assert compare(g, "c", base, noisy).verdict == "pass"
    # better by more than δ: an improvement, never a failure
    assert compare(g, "c", base, {s: v - 0.3 for s, v in base.items()}).verdict == "improvement"
    # higher-is-better metrics flip the sign
    h = Gate("success", "higher", abs_margin=0.2)
    assert compare(h, "c", {0: 1.0, 1: 1.0}, {0: 0.0, 1: 0.0}).verdict == "regression"
    # a metric that disappeared is a failure, one that never applied is n/a
    assert compare(g, "c", base, {s: None for s in base}).verdict == "missing"
    assert compare(g, "c", {0: None}, {0: None}).verdict == "n/a"


def test_default_gates_have_margins():
    assert all(math.isfinite(g.margin(1.0)) and g.margin(1.0) > 0 for g in DEFAULT_GATES)
