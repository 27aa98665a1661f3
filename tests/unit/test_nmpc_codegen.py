"""The nMPC's NLP functions compiled to C once per machine: same solves, one build, a safe fallback."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.control import codegen
from pipeline.control.config import ControlConfig
from pipeline.control.nmpc import NmpcVelocityController
from pipeline.control.nmpc_problem import NmpcProblem

N = 5  # a short horizon keeps each first build to a few seconds
STATE0 = np.array([0.1, -0.2, 0.3, 0.2, 0.05])
WEIGHTS = np.array([1.0, 10.0, 10.0, 0.5, 0.5])


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("casadi_cache")


@pytest.fixture()
def use_cache(cache, monkeypatch) -> Path:
    monkeypatch.setenv("QOLO_CASADI_CACHE", str(cache))
    return cache


def _ref(kind: str) -> np.ndarray:
    if kind == "velocity":
        return np.array([0.5, 0.2])
    return np.column_stack([np.linspace(0.1, 0.6, N + 1), np.linspace(-0.2, 0.1, N + 1)])


@pytest.mark.parametrize(
    "kind, solver", [("velocity", "fatrop"), ("position", "fatrop"), ("velocity", "ipopt")]
)
def test_generated_code_solves_like_the_in_memory_functions(use_cache, kind, solver):
    plain = NmpcProblem(kind, N, 0.05, solver=solver)
    compiled = NmpcProblem(kind, N, 0.05, solver=solver, codegen=True)
    assert plain.library is None
    assert compiled.library is not None and compiled.library.parent == use_cache
    a = plain.solve(STATE0, 0.4, _ref(kind), WEIGHTS)
    b = compiled.solve(STATE0, 0.4, _ref(kind), WEIGHTS)
    assert a["success"] and b["success"]
    assert a["iterations"] == b["iterations"]
    # the same expressions evaluated in C: equal up to round-off (bit-identical in practice)
    np.testing.assert_allclose(b["w"], a["w"], rtol=0.0, atol=1e-9)
    # a warm-started second solve goes the same way too
    a2 = plain.solve(STATE0, 0.5, _ref(kind), WEIGHTS, warm_from=a["w"])
    b2 = compiled.solve(STATE0, 0.5, _ref(kind), WEIGHTS, warm_from=b["w"])
    np.testing.assert_allclose(b2["w"], a2["w"], rtol=0.0, atol=1e-9)


def test_one_library_per_structure_and_no_temporary_files_left(use_cache):
    first = NmpcProblem("velocity", N, 0.05, codegen=True).library
    again = NmpcProblem("velocity", N, 0.05, codegen=True).library
    other = NmpcProblem("velocity", N + 1, 0.05, codegen=True).library
    assert first is not None and other is not None
    assert again == first
    assert other != first
    leftovers = [p.name for p in use_cache.iterdir() if p.suffix not in (".so", ".lock")]
    assert leftovers == []


def test_another_process_loads_the_cached_library_without_compiling(use_cache):
    lib = NmpcProblem("velocity", N, 0.05, codegen=True).library
    assert lib is not None
    built = lib.stat().st_mtime_ns
    script = (
        "import logging, sys\n"
        "logging.basicConfig(level=logging.INFO, stream=sys.stdout)\n"
        "from pipeline.control.nmpc_problem import NmpcProblem\n"
        f"p = NmpcProblem('velocity', {N}, 0.05, codegen=True)\n"
        "print('LIBRARY', p.library)\n"
    )
    env = dict(os.environ, QOLO_CASADI_CACHE=str(use_cache))
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    ).stdout
    assert f"LIBRARY {lib}" in out
    assert "compiling" not in out
    assert lib.stat().st_mtime_ns == built


def test_processes_racing_for_the_same_problem_build_it_once(tmp_path):
    script = (
        "import logging, sys\n"
        "logging.basicConfig(level=logging.INFO, stream=sys.stdout)\n"
        "from pipeline.control.nmpc_problem import NmpcProblem\n"
        f"p = NmpcProblem('position', {N}, 0.05, codegen=True)\n"
        "print('LIBRARY', p.library)\n"
    )
    env = dict(os.environ, QOLO_CASADI_CACHE=str(tmp_path))
    procs = [
        subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [proc.communicate()[0] for proc in procs]
    assert [proc.returncode for proc in procs] == [0, 0]
    libraries = {line for out in outs for line in out.splitlines() if line.startswith("LIBRARY")}
    assert len(libraries) == 1 and "None" not in libraries.pop()
    # the lock makes the second process wait for the first build and load it
    assert sum(out.count("compiling") for out in outs) == 1
    assert len(list(tmp_path.glob("*.so"))) == 1


@pytest.mark.parametrize("cc", ["/nonexistent/cc", "false"], ids=["no_compiler", "failing_build"])
def test_without_a_working_compiler_the_in_memory_functions_are_used_and_logged_once(
    tmp_path, monkeypatch, caplog, cc
):
    monkeypatch.setenv("QOLO_CASADI_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", cc)
    codegen._warn_once.cache_clear()
    with caplog.at_level(logging.WARNING, logger="pipeline.control.codegen"):
        problems = [NmpcProblem("velocity", N, 0.05, codegen=True) for _ in range(2)]
        other = NmpcProblem("velocity", N + 2, 0.05, codegen=True)
    assert all(p.library is None for p in problems + [other])
    assert len([r for r in caplog.records if "in-memory" in r.getMessage()]) == 1
    reference = NmpcProblem("velocity", N, 0.05).solve(STATE0, 0.4, _ref("velocity"), WEIGHTS)
    sol = problems[0].solve(STATE0, 0.4, _ref("velocity"), WEIGHTS)
    assert sol["success"]
    np.testing.assert_array_equal(sol["w"], reference["w"])
    # nothing half-built is left behind for another process to load
    assert [p for p in tmp_path.iterdir() if p.suffix != ".lock"] == []


def test_the_default_controller_evaluates_the_cached_library(use_cache):
    assert ControlConfig().codegen
    ctrl = NmpcVelocityController(ControlConfig(horizon=N))
    assert ctrl.problem.library is not None and ctrl.problem.library.parent == use_cache
    off = NmpcVelocityController(ControlConfig(horizon=N, codegen=False))
    assert off.problem.library is None


def test_the_bench_reports_the_first_build_into_an_empty_cache_only_for_nlp_solvers():
    from experiments.bench_stages import _first_build

    row = _first_build(ControlConfig(horizon=N))
    assert set(row) == {"first_build_s"} and row["first_build_s"] is not None
    assert _first_build(ControlConfig(horizon=N, solver="rti")) == {}
    assert _first_build(ControlConfig(horizon=N, codegen=False)) == {}


def test_a_damaged_library_in_the_cache_falls_back_to_the_in_memory_functions(
    use_cache, tmp_path, monkeypatch, caplog
):
    good = NmpcProblem("velocity", N, 0.05, codegen=True).library
    assert good is not None
    # the same key in another cache directory, holding something that is not a library
    (tmp_path / good.name).write_bytes(b"not a shared library")
    monkeypatch.setenv("QOLO_CASADI_CACHE", str(tmp_path))
    codegen._warn_once.cache_clear()
    with caplog.at_level(logging.WARNING, logger="pipeline.control.codegen"):
        problem = NmpcProblem("velocity", N, 0.05, codegen=True)
    assert problem.library is None
    assert any("cannot load" in r.getMessage() for r in caplog.records)
    reference = NmpcProblem("velocity", N, 0.05).solve(STATE0, 0.4, _ref("velocity"), WEIGHTS)
    np.testing.assert_array_equal(
        problem.solve(STATE0, 0.4, _ref("velocity"), WEIGHTS)["w"], reference["w"]
    )
