"""The top-level ``variant`` switch: "thesis" runs the thesis's algorithm as written
(experiments.config.THESIS_VARIANT applied over the file, explicit --set keys winning),
"default" runs the scenario as written; and the shipped scenarios that state it."""

import math
from pathlib import Path

import pytest

from experiments.config import (
    THESIS_VARIANT,
    ScenarioError,
    list_scenarios,
    load_scenario,
    parse_scenario,
    resolve_scenario,
    to_toml,
    with_overrides,
)
from experiments.schema import read_toml
from experiments.thesis_rows import LITERAL_ROWS, ROWS

ACCEL = "pipeline.control.nmpc_velocity.accel_weight"


def _value(sc, key):
    node = sc
    for part in key.split("."):
        node = getattr(node, part)
    return node


def _thesis_values(sc):
    return {key: _value(sc, key) for key in THESIS_VARIANT}


def _expected():
    return {k: tuple(v) if isinstance(v, (list, tuple)) else v for k, v in THESIS_VARIANT.items()}


def test_thesis_variant_applies_every_key_of_the_override_set():
    sc = load_scenario(resolve_scenario("thesis_ch8_sim_target_test1"), [("variant", "thesis")])
    assert sc.variant == "thesis"
    assert _thesis_values(sc) == _expected()


def test_thesis_variant_overrides_values_the_file_states(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('variant = "thesis"\n[goal]\nposition = [3.0, 0.0]\n'
                    "[pipeline.control.nmpc_velocity]\naccel_weight = 0.3\ntravel_direction = true\n")
    sc = load_scenario(path)
    assert _thesis_values(sc) == _expected()


def test_resolved_config_shows_the_effective_values_and_loads_back_equal(tmp_path):
    sc = load_scenario(resolve_scenario("demo_crowd_follow"), [("variant", "thesis")])
    text = to_toml(sc)
    assert 'variant = "thesis"' in text and "input_frac = 0.05" in text
    path = tmp_path / "config.toml"
    path.write_text(text)
    assert load_scenario(path) == sc


def test_explicit_set_wins_over_the_variant_and_survives_the_round_trip(tmp_path):
    sc = load_scenario(resolve_scenario("thesis_ch6_moving_target"),
                       [(ACCEL, 0.05), ("variant", "thesis")])
    assert _value(sc, ACCEL) == 0.05
    assert sc.variant_kept == (ACCEL,)
    assert sc.pipeline.control.nmpc_velocity.travel_direction is False  # the rest still applied
    path = tmp_path / "config.toml"
    path.write_text(to_toml(sc))
    again = load_scenario(path)
    assert again == sc and _value(again, ACCEL) == 0.05
    assert _value(with_overrides(sc, {"seed": 4}), ACCEL) == 0.05


def test_with_overrides_switches_a_default_scenario_to_the_thesis_variant():
    base = load_scenario(resolve_scenario("thesis_ch8_sim_target_test2"))
    sc = with_overrides(base, {"variant": "thesis"})
    assert _thesis_values(sc) == _expected()
    assert _thesis_values(base) != _expected()


def test_default_variant_changes_nothing():
    for name in ("demo_crowd_follow", "thesis_ch8_sim_target_test1", "thesis_ch6_static_ellipses"):
        path = resolve_scenario(name)
        doc = read_toml(path, "scenario")
        assert doc["variant"] == "default"
        doc.pop("variant")
        assert parse_scenario(doc, str(path)) == load_scenario(path)


def test_every_thesis_scenario_states_its_variant():
    names = [n for n in list_scenarios() if n.startswith("thesis_")] + ["demo_crowd_follow"]
    assert len(names) > 10
    for name in names:
        assert read_toml(list_scenarios()[name], "scenario").get("variant") in ("default", "thesis")


def test_bad_variant_names_the_key():
    with pytest.raises(ScenarioError, match=r"variant: expected one of default, thesis"):
        load_scenario(resolve_scenario("demo_crowd_follow"), [("variant", "literal")])


def test_variant_kept_accepts_only_keys_of_the_override_set(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('variant = "thesis"\nvariant_kept = ["robot.v_max_mps"]\n'
                    "[goal]\nposition = [3.0, 0.0]\n")
    with pytest.raises(ScenarioError, match=r"s\.toml: variant_kept: expected keys"):
        load_scenario(path)


def test_the_thesis_page_shows_every_key_of_the_override_set():
    text = (Path(__file__).resolve().parents[2] / "docs" / "thesis.md").read_text(encoding="utf-8")
    for key in THESIS_VARIANT:
        assert f"`{key}" in text, key


def test_literal_rows_are_the_rows_with_the_thesis_variant():
    for name in LITERAL_ROWS:
        row = ROWS[f"{name}_literal"]
        assert row.scenario == ROWS[name].scenario
        assert ("variant", "thesis") in row.overrides




def test_demo_starts_facing_its_target():
    sc = load_scenario(resolve_scenario("demo_crowd_follow"))
    x, y, theta = sc.robot.start
    tx, ty = sc.target.start
    bearing = math.atan2(ty - y, tx - x)
    assert abs(math.remainder(theta - bearing, 2 * math.pi)) < 0.01


def test_a_parsed_document_gets_its_variant_and_stays_unchanged():
    doc = {"variant": "thesis", "goal": {"position": [3.0, 0.0]}}
    sc = parse_scenario(doc, "doc.toml")
    assert _thesis_values(sc) == _expected()
    assert doc == {"variant": "thesis", "goal": {"position": [3.0, 0.0]}}


def test_variant_kept_that_is_not_a_list_of_keys_is_one_clear_error():
    for bad in ([{}], "accel", [1]):
        doc = {"variant": "thesis", "variant_kept": bad, "goal": {"position": [3.0, 0.0]}}
        with pytest.raises(ScenarioError, match=r"doc\.toml: variant_kept: expected keys"):
            parse_scenario(doc, "doc.toml")
