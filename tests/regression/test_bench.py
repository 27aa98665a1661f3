"""`qolo bench --quick` runs end to end and writes the documented JSON (run, not timed)."""

from __future__ import annotations

import json
import math

import pytest

from experiments.bench import REQUIRED_RATES, REQUIRED_RESULTS, RESULT_KEYS, ThesisPlanner


@pytest.fixture(scope="module")
def quick_doc(tmp_path_factory):
    from experiments.cli import main

    d = tmp_path_factory.mktemp("bench")
    out, md = d / "bench.json", d / "bench.md"
    rc = main(["bench", "--quick", "--json", str(out), "--markdown", str(md)])
    assert rc == 0
    return json.loads(out.read_text()), md.read_text()


def _pos(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v) and v > 0


def test_schema_and_required_names(quick_doc):
    doc, _ = quick_doc
    assert set(doc) >= {"environment", "results", "rates"}
    for name in REQUIRED_RESULTS:
        assert name in doc["results"], name
    for name, r in doc["results"].items():
        for k in RESULT_KEYS:
            assert k in r, (name, k)
    for name in REQUIRED_RATES:
        assert name in doc["rates"], name


def test_every_figure_finite_and_positive(quick_doc):
    doc, _ = quick_doc
    for name, r in doc["results"].items():
        for k in ("median_ms", "p99_ms", "max_ms"):
            assert _pos(r[k]), (name, k, r[k])
        assert isinstance(r["n"], int) and r["n"] > 0
        assert r["p99_ms"] <= r["max_ms"] + 1e-9 and r["median_ms"] <= r["max_ms"] + 1e-9
        if r["baseline_median_ms"] is None:
            assert r["ratio"] is None
        else:
            assert _pos(r["baseline_median_ms"]) and _pos(r["ratio"]), name
            assert r["ratio"] == pytest.approx(r["baseline_median_ms"] / r["median_ms"])
    for name, v in doc["rates"].items():
        if v is None:  # only rendering may be skipped (no EGL), and then with a reason
            assert name.startswith("render."), name
            assert doc["skipped"].get(name)
        else:
            assert _pos(v), (name, v)


def test_baselines_present_where_the_thesis_has_one(quick_doc):
    doc, _ = quick_doc
    res = doc["results"]
    for name in ("perception.default.2x360", "perception.kmeans.2x360", "perception.gmm.2x360",
                 "planning.modulation.20", "planning.reference_points.10", "control.nmpc_velocity.N20",
                 "control.nmpc_position.N20", "control.bounded_mpc.N20", "step.full"):
        assert res[name]["baseline_median_ms"] is not None, name
    for name in ("sim.physics_step.20peds", "sim.lidar_scan.2x360"):
        assert res[name]["baseline_median_ms"] is None


def test_closed_loop_floor_figures_side_by_side(quick_doc):
    """The closed loop's cost per period and its parts are reported beside the simulator floor
    measured in the same loop (the ratios are the medians' quotients, not thresholds)."""
    doc, md = quick_doc
    res, rates = doc["results"], doc["rates"]
    floor = res["sim.floor.20peds"]["median_ms"]
    for tag in ("", ".simple"):
        period = res[f"closed_loop.period.20peds{tag}"]
        assert _pos(period["median_ms"]) and _pos(period["floor_median_ms"])
        if not tag:  # the full stack's loop is the one the floor row comes from
            assert period["floor_median_ms"] == pytest.approx(floor)
        ratio = rates[f"closed_loop.floor_ratio.20peds{tag}"]
        assert ratio == pytest.approx(period["median_ms"] / period["floor_median_ms"])
        assert _pos(rates[f"closed_loop.floor_ratio.20peds{tag}.cpu"])
    for name in ("crowd.social_force.20peds", "crowd.orca.20peds", "sim.people_detector.20peds",
                 "evaluation.perception_scorer.20peds"):
        r = res[name]
        assert _pos(r["physics_median_ms"]) and _pos(r["vs_physics"]), name
        assert r["vs_physics"] == pytest.approx(r["median_ms"] / r["physics_median_ms"])
    assert res["sim.floor.20peds"]["physics_median_ms"] < floor
    for tag in ("ground_truth", "full"):
        assert _pos(rates[f"env.steps_per_s.{tag}"]) and _pos(rates[f"env.steps_per_s.{tag}.cpu"])
    for goal in ("closed_loop.floor_ratio.20peds", "closed_loop.floor_ratio.20peds.simple",
                 "crowd.social_force.20peds.vs_physics", "control.nmpc_velocity.N20.ratio"):
        g = doc["goals"][goal]
        op, target = g["goal"].split()
        assert _pos(g["value"])
        assert g["met"] == (g["value"] <= float(target) if op == "<=" else g["value"] >= float(target))
    assert "| `closed_loop.floor_ratio.20peds` |" in md


def test_environment_block(quick_doc):
    doc, md = quick_doc
    env = doc["environment"]
    for k in ("cpu_model", "logical_cores", "load_average_start", "load_average_end", "python", "numpy",
              "mujoco", "casadi", "scikit-learn", "date", "blas_threads"):
        assert env.get(k) is not None, k
    assert env["blas_threads"] == 1
    assert all(p["num_threads"] == 1 for p in env.get("thread_pools_pinned", []))
    assert "| `step.full` |" in md and env["date"] in md


def test_thesis_planner_matches_loop_baseline():
    """The thesis planner's velocity is the loop baseline's (saturated) on a simple scene."""
    import numpy as np

    from pipeline.planning import PlannerConfig
    from pipeline.planning.baseline import loop_modulated_velocity
    from pipeline.planning.modulation import linear_ds, saturate
    from pipeline.types import Obstacles, RobotState, Target

    obs = Obstacles(center=[[2.0, 0.3]], axes_m=[[0.5, 0.5]], angle_rad=[0.0], velocity=[[0.0, 0.0]],
                    angular_velocity_radps=[0.0])
    cfg = PlannerConfig(attractor="target", target_as_obstacle=False, attractor_inside_policy="keep")
    out = ThesisPlanner(cfg).step(RobotState(t_s=0.0, pose=[0.0, 0.0, 0.0]), obs,
                                  Target(position=[5.0, 0.0], velocity=[0.0, 0.0], track_id=1, visible=True),
                                  None, 0.0)
    f = linear_ds(np.zeros(2), [5.0, 0.0], [0.0, 0.0])
    ref = loop_modulated_velocity(np.zeros(2), f.reshape(2), [dict(center=np.array([2.0, 0.3]),
                                                                   axes=np.array([0.5, 0.5]), angle=0.0)])
    np.testing.assert_allclose(out.xi_dot, saturate(ref.reshape(1, 2), cfg.max_speed_mps)[0], atol=1e-9)
