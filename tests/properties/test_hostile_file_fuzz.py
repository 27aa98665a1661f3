"""Fuzz of the findings hardened by bounded input, link refusal, start-contact refusal and header
escaping: each has a small derandomized class in the default suite and a longer one marked slow.

- links: a symbolic link (to a file, to a folder, dangling) planted at a random one of the paths
  a writer uses is refused naming it, and its target is never written;
- bounds: random nesting depths, key lengths, integer sizes and people counts either load or are
  refused with one short line naming the file (never another exception);
- start contact: the loader refuses a start exactly when MuJoCo's own distance from the footprint
  to the obstacle is negative (an independent oracle: the compiled model's geoms);
- header: any text, control characters and lone surrogates included, becomes comments that
  parse as TOML and encode as UTF-8.
"""

from __future__ import annotations

import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from experiments.config import load_scenario
from experiments.io import UnsafeOutputError, atomic_dir, atomic_write_text
from experiments.schema import MAX_MESSAGE_CHARS, ScenarioError, dumps_toml
from sim.crowd.spawn import MAX_CROWD_PEOPLE

GOOD = 'name = "ok"\nduration_s = 0.2\n[goal]\nposition = [1.0, 0.0]\n'
FAST = settings(derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --------------------------------------------------------------------------------- links
SLOTS = ("lock", "folder", "scratch_file")
KINDS = ("file", "folder", "dangling")


def check_planted_link(slot: str, kind: str) -> None:
    """Plant a link of ``kind`` at ``slot`` of a run folder's writer; the writer must refuse it
    naming it, and leave what the link points at as it was."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        victim_file, victim_dir = root / "victim.txt", root / "victim_dir"
        victim_file.write_text("precious", encoding="utf-8")
        victim_dir.mkdir()
        target = {"file": victim_file, "folder": victim_dir, "dangling": root / "nothing"}[kind]
        parent = root / "runs" / "s"
        parent.mkdir(parents=True)
        run = parent / "0"
        planted = {"lock": parent / ".0.lock", "folder": run,
                   "scratch_file": run / ".metrics.tmp.json"}[slot]
        if slot == "scratch_file":
            run = root / "plain"
            run.mkdir()
            planted = run / ".metrics.tmp.json"
        planted.symlink_to(target)
        with pytest.raises(UnsafeOutputError) as exc:
            if slot == "scratch_file":
                atomic_write_text(run / "metrics.json", "{}")
            else:
                with atomic_dir(run) as scratch:
                    (scratch / "metrics.json").write_text("{}", encoding="utf-8")
        assert str(planted) in str(exc.value) and "\n" not in str(exc.value)
        assert victim_file.read_text(encoding="utf-8") == "precious"
        assert list(victim_dir.iterdir()) == [] and not (root / "nothing").exists()
        assert planted.is_symlink()  # left for the user to see


@settings(FAST, max_examples=9)
@given(st.sampled_from(SLOTS), st.sampled_from(KINDS))
def test_a_planted_link_is_refused_and_never_written_through(slot, kind):
    check_planted_link(slot, kind)


@pytest.mark.slow
def test_every_planted_link_is_refused_through_the_cli(tmp_path, capsys):
    from experiments.cli import main

    for slot in ("lock", "folder"):
        for kind in KINDS:
            root = tmp_path / f"{slot}-{kind}"
            (root / "runs" / "ok").mkdir(parents=True)
            victim = root / "victim.txt"
            victim.write_text("precious", encoding="utf-8")
            if kind == "folder":
                victim = root / "victim_dir"
                victim.mkdir()
            target = root / "nothing" if kind == "dangling" else victim
            planted = root / "runs" / "ok" / (".0.lock" if slot == "lock" else "0")
            planted.symlink_to(target)
            (root / "ok.toml").write_text(GOOD, encoding="utf-8")
            code = main(["run", str(root / "ok.toml"), "--out", str(root / "runs"), "--quiet",
                         "--no-rerun"])
            err = capsys.readouterr().err.strip()
            assert code == 2 and str(planted) in err and len(err.splitlines()) == 1, err
            assert not (root / "nothing").exists()
            assert (victim.read_text() == "precious" if victim.is_file()
                    else list(victim.iterdir()) == [])


# --------------------------------------------------------------------------------- bounds
@st.composite
def bounded_documents(draw):
    """A valid scenario with one of: a nested list, a long key, a huge integer, many people."""
    kind = draw(st.sampled_from(("depth", "key", "integer", "people")))
    if kind == "depth":
        n = draw(st.integers(1, 3000))
        return GOOD + f"[robot]\nstart = {'[' * n}{']' * n}\n"
    if kind == "key":
        n = draw(st.integers(1, 20_000))
        return GOOD + f"[robot]\n{'k' * n} = 1\n"
    if kind == "integer":
        digits = draw(st.integers(1, 6000))
        key = draw(st.sampled_from(("duration_s", "seed")))
        return f"{key} = {'9' * digits}\n" + GOOD.replace("duration_s = 0.2\n", "")
    n = draw(st.integers(MAX_CROWD_PEOPLE - 3, MAX_CROWD_PEOPLE + 3))
    return GOOD + "".join(f"[[pedestrians]]\nstart = [{10 + i % 50}.0, {10 + i // 50}.0]\n"
                          for i in range(n))


def check_bounded(text: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "case.toml"
        path.write_text(text, encoding="utf-8")
        try:
            load_scenario(path)
        except ScenarioError as exc:
            msg = str(exc)
            assert msg.startswith(f"{path}: ") and "\n" not in msg, msg[:300]
            assert len(msg) <= MAX_MESSAGE_CHARS + 40, len(msg)


@settings(FAST, max_examples=12)
@given(bounded_documents())
def test_an_unbounded_input_loads_or_is_refused_in_one_short_line(text):
    check_bounded(text)


@pytest.mark.slow
@settings(derandomize=True, deadline=None, max_examples=120,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(bounded_documents())
def test_many_unbounded_inputs_load_or_are_refused_in_one_short_line(text):
    check_bounded(text)


# --------------------------------------------------------------------------------- start contact
@st.composite
def obstacle_tables(draw):
    shape = draw(st.sampled_from(("circle", "box", "wall", "ellipse")))
    c = [draw(st.floats(-2.0, 2.0)), draw(st.floats(-2.0, 2.0))]
    size = st.floats(0.05, 1.5)
    table = {"shape": shape, "center": c, "angle_rad": draw(st.floats(-3.2, 3.2))}
    if shape == "circle":
        table["radius_m"] = draw(size)
    elif shape == "box":
        table["half_extents"] = [draw(size), draw(size)]
    elif shape == "ellipse":
        table["semi_axes"] = [draw(size), draw(size)]
    else:
        table = {"shape": shape, "start": c, "end": [draw(st.floats(-3, 3)), draw(st.floats(-3, 3))],
                 "thickness_m": draw(st.floats(0.02, 0.5))}
    pose = [draw(st.floats(-1.5, 1.5)), draw(st.floats(-1.5, 1.5)), draw(st.floats(-3.2, 3.2))]
    return pose, table


def check_start(pose, table) -> None:
    from sim.world import World

    if table["shape"] == "wall":
        assume(np.hypot(*np.subtract(table["end"], table["start"])) > 0.01)
    doc = GOOD + f"[robot]\nstart = {pose}\n" + dumps_toml({"obstacles": [table]})
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "case.toml"
        path.write_text(doc, encoding="utf-8")
        try:
            sc = load_scenario(path)
            refused = False
        except ScenarioError as exc:
            assert "robot.start" in str(exc) and "obstacles[0]" in str(exc), str(exc)
            refused = True
            sc = load_scenario(path, [("robot.allow_start_in_contact", True)])
    clearance = World(sc.world_spec(), np.random.default_rng(0)).obstacle_clearance()
    # an ellipse is a 32-gon in the plane and a 128-gon prism in MuJoCo: a centimetre between
    assume(abs(clearance) > 0.02)
    event("refused" if refused else "accepted")
    assert refused == (clearance < 0), (refused, clearance, pose, table)


@settings(FAST, max_examples=15)
@given(obstacle_tables())
def test_a_start_is_refused_exactly_when_mujoco_finds_the_footprint_inside(case):
    check_start(*case)


@pytest.mark.slow
@settings(derandomize=True, deadline=None, max_examples=200,
          suppress_health_check=[HealthCheck.too_slow])
@given(obstacle_tables())
def test_many_starts_are_refused_exactly_when_mujoco_finds_the_footprint_inside(case):
    check_start(*case)


# --------------------------------------------------------------------------------- header
def check_header(header: str) -> None:
    text = dumps_toml({"x": 1}, header)
    text.encode("utf-8")  # writable
    assert tomllib.loads(text) == {"x": 1}
    comments = [ln for ln in text.split("\n") if ln.startswith("#")]
    # one comment per header line (none without a header), no line split by what it holds
    assert len(comments) == (len(header.split("\n")) if header else 0)


@settings(FAST, max_examples=200)
@given(st.text(alphabet=st.characters(codec=None, categories=None), max_size=60))
def test_any_header_text_becomes_comments_that_parse(header):
    check_header(header)


@pytest.mark.slow
@settings(derandomize=True, deadline=None, max_examples=3000)
@given(st.text(max_size=400))
def test_much_header_text_becomes_comments_that_parse(header):
    check_header(header)
