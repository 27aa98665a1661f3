"""The scenario configuration tree: every shipped scenario and sweep cell loads, resolves and
round-trips through config.toml; --set converts by the field's type; derived quantities (robot
limits, control period, deadline) have one definition; the reference in docs/configuration.md is in sync."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import pytest

from experiments.cli import main
from experiments.config import (
    list_scenarios,
    load_scenario,
    parse_scenario,
    to_toml,
    with_overrides,
)
from experiments.reference import reference_markdown, update_reference
from experiments.schema import ScenarioError, parse_assignment
from experiments.sweep import expand_cells, list_sweeps, load_sweep

ROOT = Path(__file__).resolve().parents[2]


def _round_trip(sc):
    again = parse_scenario(tomllib.loads(to_toml(sc)), "config.toml")
    assert again == sc
    assert to_toml(again) == to_toml(sc)  # and the written form is stable


@pytest.mark.parametrize("name", sorted(list_scenarios()))
def test_shipped_scenario_loads_resolves_and_round_trips(name):
    _round_trip(load_scenario(list_scenarios()[name]))


@pytest.mark.parametrize("name", sorted(list_sweeps()))
def test_shipped_sweep_cells_resolve_and_round_trip(name):
    cells = expand_cells(load_sweep(list_sweeps()[name]))
    assert cells
    for cell in cells:
        if cell.kind != "episode":
            continue
        payload = json.loads(cell.payload_json)
        _round_trip(parse_scenario(payload["doc"], payload["source"]))


def test_config_toml_holds_every_default():
    doc = tomllib.loads(to_toml(load_scenario(list_scenarios()["thesis_ch6_static_ellipses"])))
    assert doc["robot"]["v_max_mps"] == 1.5 and doc["robot"]["rate_limit"] is True
    assert doc["pipeline"]["control"]["nmpc_velocity"]["gain_set"]
    assert doc["sim"]["people_detector"]["rate_hz"] == 10.0
    assert doc["pipeline"]["deadline_ms"] == 50.0
    assert "limits" not in doc["pipeline"]["control"]  # derived from [robot], not written twice
    assert "dt_s" not in doc["pipeline"]["control"]


def test_controllers_take_the_robot_limits_period_and_deadline():
    sc = load_scenario(list_scenarios()["thesis_ch6_static_ellipses"], [
        ("robot.v_max_mps", 0.4), ("robot.omega_max_radps", 1.0),
        ("sim.physics.control_dt_s", 0.1), ("pipeline.deadline_ms", 30.0)])
    c = sc.pipeline.control
    assert (c.limits.v_max_mps, c.limits.omega_max_radps) == (0.4, 1.0)
    assert c.limits.accel_max_mps2 == sc.robot.accel_max_mps2
    assert c.dt_s == 0.1 and c.deadline_ms == 30.0
    # replacing the robot re-derives the controllers' limits
    sc2 = dataclasses.replace(sc, robot=dataclasses.replace(sc.robot, v_max_mps=0.7))
    assert sc2.pipeline.control.limits.v_max_mps == 0.7


def test_no_rate_limit_removes_acceleration_limits_everywhere():
    sc = load_scenario(list_scenarios()["thesis_ch6_static_ellipses"], [("robot.rate_limit", False)])
    lim = sc.pipeline.control.limits
    assert lim.accel_max_mps2 == float("inf") and lim.ang_accel_max_radps2 == float("inf")
    assert lim.v_max_mps == sc.robot.v_max_mps
    _round_trip(sc)


@pytest.mark.parametrize("text,key,value", [
    ("robot.v_max_mps=0.4", "robot.v_max_mps", 0.4),
    ("metrics.follow_side=right", "metrics.follow_side", "right"),
    ("pipeline.control.horizon=7", "pipeline.control.horizon", 7),
    ("robot.start=[1, 2, 0.5]", "robot.start", [1, 2, 0.5]),
    ("robot.rate_limit=false", "robot.rate_limit", False),
    ('render.camera="top"', "render.camera", "top"),
])
def test_set_values_are_read_as_toml_then_typed_by_the_field(text, key, value):
    assert parse_assignment(text) == (key, value)


def test_set_converts_by_field_type_and_validates_like_the_file():
    path = list_scenarios()["thesis_ch6_static_ellipses"]
    sc = load_scenario(path, [parse_assignment("robot.v_max_mps=1"),
                              parse_assignment("robot.start=[1, 2, 0]")])
    assert sc.robot.v_max_mps == 1.0 and isinstance(sc.robot.v_max_mps, float)
    assert sc.robot.start == (1.0, 2.0, 0.0)
    with pytest.raises(ScenarioError, match=r"pipeline\.control\.horizon"):
        load_scenario(path, [("pipeline.control.horizon", 0)])
    with pytest.raises(ScenarioError, match=r"robot\.v_max_mps: expected a number"):
        with_overrides(sc, {"robot.v_max_mps": "fast"})


def test_qolo_config_prints_the_resolved_tree(capsys):
    assert main(["config", "thesis_ch6_static_ellipses", "--set", "robot.v_max_mps=0.4"]) == 0
    doc = tomllib.loads(capsys.readouterr().out)
    assert doc["robot"]["v_max_mps"] == 0.4
    assert doc["name"] == "thesis_ch6_static_ellipses"
    sc = parse_scenario(doc, "printed")
    assert sc.pipeline.control.limits.v_max_mps == 0.4


def test_qolo_config_bad_set_exits_2(capsys):
    assert main(["config", "thesis_ch6_static_ellipses", "--set", "robot.v_max_mps=-1"]) == 2
    err = capsys.readouterr().err
    assert "robot.v_max_mps" in err and "(0, 10]" in err


def test_docs_configuration_reference_is_generated_from_the_dataclasses():
    page = ROOT / "docs" / "configuration.md"
    text = page.read_text(encoding="utf-8")
    assert update_reference(page, text) == text, (
        "docs/configuration.md reference is stale: run "
        "`python -c 'from experiments.reference import update_reference as u; from pathlib import Path; "
        "p = Path(\"docs/configuration.md\"); p.write_text(u(p))'`")
    ref = reference_markdown()
    for key in ("`robot.v_max_mps`", "`robot.rate_limit`", "`pipeline.control.horizon`",
                "`sim.people_detector.miss_rate`", "`pipeline.deadline_ms`"):
        assert key in ref
    assert "pipeline.control.limits" not in ref and "`source`" not in ref
