"""Bounded input: a configuration file, its nesting, its keys, its integers and its number of
people are bounded, so that a hostile file is refused at load time (exit 2, one short keyed line,
nothing written) instead of exhausting memory, the stack or MuJoCo's arena."""

from __future__ import annotations

import json

import pytest

from experiments.cli import main
from experiments.regress import load_suite, read_baseline
from experiments.schema import (
    MAX_DEPTH,
    MAX_FILE_BYTES,
    MAX_KEY_CHARS,
    MAX_MESSAGE_CHARS,
    ScenarioError,
    parse_assignment,
    read_toml,
)
from sim.crowd.spawn import MAX_CROWD_PEOPLE
from tests.unit.test_bad_config import GOOD, _run_bad


def _peds(n: int) -> str:
    return "".join(f"[[pedestrians]]\nstart = [{10 + i % 50}.0, {10 + i // 50}.0]\n"
                   for i in range(n))


@pytest.mark.parametrize("digits", [400, 5000])
def test_a_huge_integer_in_a_float_field_is_refused_naming_the_key(tmp_path, capsys, digits):
    err = _run_bad(tmp_path, capsys, GOOD.replace("duration_s = 0.2",
                                                  "duration_s = 1" + "0" * digits))
    assert len(err) < 400, err
    assert ("duration_s" in err and "2^63" in err) or "malformed TOML" in err, err


def test_a_huge_integer_in_an_integer_field_is_refused(tmp_path, capsys):
    err = _run_bad(tmp_path, capsys, "seed = 1" + "0" * 30 + "\n" + GOOD)
    assert "seed" in err and "2^63" in err


def test_a_file_nested_deeper_than_the_bound_is_refused(tmp_path, capsys):
    deep = "[" * 50_000 + "]" * 50_000
    err = _run_bad(tmp_path, capsys, GOOD + f"[robot]\nstart = {deep}\n")
    assert f"nested deeper than {MAX_DEPTH}" in err


def test_nesting_just_past_the_bound_is_refused_without_the_stack(tmp_path, capsys):
    deep = "[" * (MAX_DEPTH + 2) + "]" * (MAX_DEPTH + 2)
    err = _run_bad(tmp_path, capsys, GOOD + f"[robot]\nstart = {deep}\n")
    assert "robot.start" in err and f"nested deeper than {MAX_DEPTH}" in err


def test_a_deeply_nested_set_value_is_refused(tmp_path, capsys):
    path = tmp_path / "ok.toml"
    path.write_text(GOOD)
    code = main(["run", str(path), "--out", str(tmp_path / "runs"), "--quiet", "--set",
                 "robot.start=" + "[" * 50_000 + "]" * 50_000])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "robot.start" in err, err
    assert not (tmp_path / "runs").exists()


def test_a_file_larger_than_the_bound_is_refused_without_reading_it_whole(tmp_path, capsys):
    path = tmp_path / "huge.toml"
    with open(path, "wb") as fh:  # sparse: 3 GB on paper, nothing on disk
        fh.write(GOOD.encode())
        fh.truncate(3 << 30)
    with pytest.raises(ScenarioError, match="larger than 1 MiB"):
        read_toml(path, "scenario")
    err = _run_bad(tmp_path, capsys, GOOD + "#" * MAX_FILE_BYTES + "\n")
    assert "larger than 1 MiB" in err


def test_a_long_key_is_refused_with_its_start_on_a_short_line(tmp_path, capsys):
    key = "k" * 200_000
    err = _run_bad(tmp_path, capsys, GOOD + f"[robot]\n{key} = 1\n")
    assert len(err) < 400, err
    assert f"robot.{'k' * 40}..." in err and "200000 characters" in err
    assert str(MAX_KEY_CHARS) in err


def test_a_long_key_in_a_set_assignment_is_refused():
    with pytest.raises(ScenarioError, match="characters; at most") as exc:
        parse_assignment("robot." + "x" * 10_000 + "=1")
    assert len(str(exc.value)) < 300


def test_an_error_line_is_bounded_whatever_it_quotes(tmp_path, capsys):
    err = _run_bad(tmp_path, capsys, GOOD + "[robot]\nstart = '" + "x" * 500_000 + "'\n")
    assert err.startswith(f"qolo: error: {tmp_path / 'bad.toml'}: robot.start:"), err[:200]
    assert len(err) <= MAX_MESSAGE_CHARS + 100
    assert len(str(ScenarioError("y" * 10**6))) <= MAX_MESSAGE_CHARS + 40


def test_more_explicit_pedestrians_than_a_world_holds_are_refused(tmp_path, capsys):
    err = _run_bad(tmp_path, capsys, GOOD + _peds(MAX_CROWD_PEOPLE + 1))
    assert "pedestrians" in err and f"at most {MAX_CROWD_PEOPLE}" in err


def test_explicit_pedestrians_and_a_crowd_together_are_bounded(tmp_path, capsys):
    err = _run_bad(tmp_path, capsys, GOOD + _peds(5) + "[crowd]\nlayout = 'random_crossing'\n"
                   "region = [-100.0, -100.0, 100.0, 100.0]\ncount = 998\n")
    assert "5 people" in err and "998 of [crowd]" in err and f"at most {MAX_CROWD_PEOPLE}" in err


def test_a_baseline_nested_too_deep_is_bad_input(tmp_path):
    path = tmp_path / "baseline.json"
    path.write_text('{"cases": ' + "[" * 50_000 + "]" * 50_000 + "}")
    suite = load_suite("default")
    with pytest.raises(ScenarioError, match="nested deeper"):
        read_baseline(path, suite)
    # A shallow document gets past the bounds to the checks of its content.
    path.write_text(json.dumps({"cases": {}}))
    with pytest.raises(ScenarioError, match="suite"):
        read_baseline(path, suite)
