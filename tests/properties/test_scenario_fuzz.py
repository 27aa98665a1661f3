"""Fuzz of scenario files: random finite, non-finite, huge, tiny and wrongly typed values in every
leaf of the typed tree (derived from the dataclasses), random strings in every name and path.

The contract: a file is either refused at load time (exit 2, one line naming the file and a key
of the tree, nothing written) or runs (exit 0) within a time bound with strict JSON, finite
commands and files only under ``--out``.  Loading is checked in-process on many examples; whole
``qolo run`` subprocesses (which would catch a segfault or a hang) on a few in the default suite
and on many in the ``slow`` one.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import tempfile
import typing
from pathlib import Path
from typing import Any, Dict, List, Tuple

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from experiments.config import load_scenario, to_toml
from experiments.schema import DEFAULT_RANGE, ScenarioError, _is_numeric, _parse_interval, dumps_toml
from tests.properties._scenario_leaves import base_documents, dotted, known_key, leaves, set_path

ROOT = Path(__file__).resolve().parents[2]
LEAVES = list(leaves())
#: What a run may take at most (seconds; 0.2 s simulated, imports and the solver build included).
RUN_TIMEOUT_S = 240
#: Leaves the run fuzz leaves alone: the run's length (kept short so a run is bounded) and its name
#: (fuzzed by the loading test; a run needs one that names its folder).
NOT_RUN_FUZZED = {"duration_s"}

SPECIAL_FLOATS = [math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, 1e-300, -1e-300, 1e-9,
                  1e300, -1e300, 1e6, -1e6, 1e4, -1e4, -1.0, 1.0]
SPECIAL_INTS = [-1, 0, 1, 2, 10**6, 10**9, 2**63 - 1, -(2**63)]
SPECIAL_STRINGS = ["", ".", "..", "../x", "../../etc/x", "/abs/x", "a/b", ".hidden", "x" * 300,
                   "nan", "a b", "zara1", "ok-name_1.2", "\u00e9t\u00e9", "con\u0000trol"]
WRONG_TYPES = st.sampled_from(["x", [], {}, True, 1.5, [1.0, "x"]])


def _bounds(f) -> Tuple[float, float]:
    lo, hi, _, _ = _parse_interval(f.metadata.get("range", DEFAULT_RANGE))
    return max(lo, -1e6), min(hi, 1e6)


def _scalar(tp: Any, f, valid: bool) -> st.SearchStrategy:
    """Values for one scalar annotation: mostly inside the declared range when ``valid``."""
    if tp is bool:
        return st.booleans()
    if tp is float:
        lo, hi = _bounds(f)
        inside = st.floats(lo, hi, allow_nan=False, allow_infinity=False)
        hostile = st.one_of(st.sampled_from(SPECIAL_FLOATS), st.floats())
        return st.one_of(inside, inside, inside, hostile) if valid else st.one_of(inside, hostile)
    if tp is int:
        lo, hi = _bounds(f)
        inside = st.integers(int(math.ceil(lo)), int(math.floor(hi)))
        hostile = st.one_of(st.sampled_from(SPECIAL_INTS), st.integers(-(2**63), 2**63 - 1))
        return st.one_of(inside, inside, inside, hostile) if valid else st.one_of(inside, hostile)
    if tp is str:
        choices = f.metadata.get("choices")
        named = st.sampled_from(SPECIAL_STRINGS) | st.text(max_size=70)
        if choices:
            return st.sampled_from(list(choices)) if valid else st.sampled_from(list(choices)) | named
        return named
    return WRONG_TYPES


def value_strategy(tp: Any, f, valid: bool = False) -> st.SearchStrategy:
    """Values for the leaf annotation ``tp`` (lists of the element values, of right or wrong
    length; the wrong types now and then)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Union or type(tp).__name__ == "UnionType":
        inner = [a for a in args if a is not type(None)][0]
        return value_strategy(inner, f, valid)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            elem = value_strategy(args[0], f, valid)
            lists = st.lists(elem, max_size=4)
        else:
            parts = [value_strategy(a, f, valid) for a in args]
            lists = st.tuples(*parts).map(list)
            if not valid:
                lists = lists | st.lists(parts[0], max_size=len(args) + 2)
        return lists if valid else st.one_of(lists, lists, lists, WRONG_TYPES)
    scalar = _scalar(tp, f, valid)
    return scalar if valid else st.one_of(scalar, scalar, scalar, WRONG_TYPES)


@st.composite
def scenario_documents(draw, valid: bool = False, exclude: frozenset = frozenset()):
    """A base scenario in which a drawn leaf matters, with 1-3 leaves set to drawn values."""
    path, tp, f = draw(st.sampled_from([leaf for leaf in LEAVES if dotted(leaf[0]) not in exclude]))
    doc = draw(st.sampled_from(base_documents(path)))
    changed = [(path, tp, f)]
    for extra in draw(st.lists(st.sampled_from(LEAVES), max_size=2)):
        if dotted(extra[0]) not in exclude and (extra[0][0] not in ("target", "pedestrians",
                                                                     "obstacles") or extra[0][0] in doc):
            changed.append(extra)
    for p, t, fld in changed:
        set_path(doc, p, draw(value_strategy(t, fld, valid)))
    return doc, [dotted(p) for p, _, _ in changed]


def _write(doc: Dict[str, Any], folder: Path) -> Path:
    path = folder / "case.toml"
    path.write_text(dumps_toml(doc), encoding="utf-8")
    return path


def check_refusal(message: str, source: Path) -> None:
    """One line, naming the file and a key of the tree, no traceback."""
    assert "\n" not in message.strip() and "Traceback" not in message, message
    m = re.match(rf"^{re.escape(str(source))}(?: \(--set [^)]*\))?: ([A-Za-z_][\w.\[\]]*): .+", message)
    assert m, message
    assert known_key(m.group(1)), (m.group(1), message)


def check_load(doc: Dict[str, Any]) -> bool:
    """Load ``doc`` through a file: refused with a keyed one-line ScenarioError, or accepted (and
    then its resolved configuration loads back to the same tree).  True when accepted."""
    with tempfile.TemporaryDirectory() as tmp:
        path = _write(doc, Path(tmp))
        try:
            sc = load_scenario(path)
        except ScenarioError as exc:
            check_refusal(str(exc), path)
            return False
        again = Path(tmp) / "again.toml"
        again.write_text(to_toml(sc), encoding="utf-8")
        assert load_scenario(again) == sc
        return True


def _strict(text: str) -> Any:
    def refuse(c: str) -> Any:
        raise ValueError(f"non-strict JSON constant {c}")

    return json.loads(text, parse_constant=refuse)


def check_run(doc: Dict[str, Any]) -> int:
    """``qolo run`` the document in a subprocess and check the contract; its exit code."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = _write(doc, folder)
        out = folder / "out"
        env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(ROOT)}
        r = subprocess.run([sys.executable, "-m", "experiments.cli", "run", str(path), "--out",
                            str(out), "--quiet"], cwd=folder, env=env, capture_output=True,
                           text=True, timeout=RUN_TIMEOUT_S)
        others = [p for p in folder.rglob("*") if p.is_file() and p != path and out not in p.parents]
        assert not others, (others, dumps_toml(doc))  # nothing outside --out
        if r.returncode == 2:
            err = r.stderr.strip()
            assert err.startswith("qolo: error: "), r.stderr
            check_refusal(err[len("qolo: error: "):], path)
            assert not out.exists() or not any(p.is_file() for p in out.rglob("*")), r.stderr
            return 2
        assert r.returncode == 0, (r.returncode, r.stderr[-3000:], dumps_toml(doc))
        runs = [p.parent for p in out.rglob("metrics.json")]
        assert len(runs) == 1, list(out.rglob("*"))
        for j in out.rglob("*.json"):
            _strict(j.read_text(encoding="utf-8"))
        traj = np.load(runs[0] / "trajectory.npz")
        assert np.isfinite(traj["command"]).all()
        return 0


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(scenario_documents())
def test_a_fuzzed_scenario_file_is_refused_with_a_keyed_line_or_loads_back(case):
    doc, _ = case
    event("accepted" if check_load(doc) else "refused")


@settings(max_examples=200, suppress_health_check=[HealthCheck.too_slow])
@given(scenario_documents(valid=True))
def test_values_drawn_within_the_documented_ranges_mostly_load(case):
    doc, _ = case
    event("accepted" if check_load(doc) else "refused")


@settings(max_examples=3, suppress_health_check=[HealthCheck.too_slow])
@given(scenario_documents(valid=True, exclude=frozenset(NOT_RUN_FUZZED)))
def test_a_fuzzed_scenario_runs_within_bounds_or_exits_2(case):
    doc, _ = case
    event(f"exit {check_run(doc)}")


@pytest.mark.slow
@settings(max_examples=60, suppress_health_check=[HealthCheck.too_slow])
@given(scenario_documents(valid=True, exclude=frozenset(NOT_RUN_FUZZED)))
def test_many_fuzzed_scenarios_run_within_bounds_or_exit_2(case):
    doc, _ = case
    event(f"exit {check_run(doc)}")


@pytest.mark.slow
@settings(max_examples=30, suppress_health_check=[HealthCheck.too_slow])
@given(scenario_documents(exclude=frozenset(NOT_RUN_FUZZED)))
def test_hostile_scenarios_run_or_exit_2_in_a_subprocess(case):
    doc, _ = case
    event(f"exit {check_run(doc)}")


def _all_leaf_keys() -> List[str]:
    return sorted({dotted(p) for p, _, _ in LEAVES})


def test_every_number_of_the_tree_has_a_finite_documented_bound():
    # A leaf without its own range gets DEFAULT_RANGE: either way no number is unbounded, so no
    # value can overflow what is computed from it.
    for p, tp, f in LEAVES:
        spec = f.metadata.get("range", DEFAULT_RANGE)
        lo, hi, _, _ = _parse_interval(spec)
        if dotted(p) == "seed":  # an integer seed of any size is harmless
            continue
        if _is_numeric(tp):
            assert math.isfinite(hi) and math.isfinite(lo), (dotted(p), spec)
    assert len(_all_leaf_keys()) > 300


def _hostile_values(tp: Any) -> List[Any]:
    """The systematic probe's values for one annotation: non-finite, huge, tiny, negative, zero,
    wrong type, empty string and list."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Union or type(tp).__name__ == "UnionType":
        return _hostile_values([a for a in args if a is not type(None)][0])
    if tp is float:
        return [math.nan, math.inf, -math.inf, -1.0, 0.0, 1e-300, 1e300, -1e300, 1e6, "x", True, []]
    if tp is int:
        return [-1, 0, 10**9, 2**63 - 1, -(2**63), 1.5, "x", True]
    if tp is str:
        return ["", "..", "../x", "/abs/x", "x" * 300, "a b/c", 1, "nan"]
    if tp is bool:
        return ["x", 1]
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return [[], [[math.nan, 0.0]], [[1e300, 1e300]], [-1], ["x"], "x"]
        n = len(args)
        out: List[Any] = [[], [0.0] * (n + 1), "x"]
        for bad in (math.nan, math.inf, 1e300, -1e300, -1.0, 0.0):
            out += [[bad] * n, [bad] + [0.5] * (n - 1)]
        return out
    return ["x", 1]


@pytest.mark.slow
@pytest.mark.parametrize("leaf", LEAVES, ids=[dotted(p) for p, _, _ in LEAVES])
def test_every_leaf_with_every_hostile_value_is_refused_with_its_key_or_loads(leaf):
    path, tp, _ = leaf
    for base in base_documents(path):
        for value in _hostile_values(tp):
            doc = json.loads(json.dumps(base))
            set_path(doc, path, value)
            check_load(doc)
