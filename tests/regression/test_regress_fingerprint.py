"""`qolo regress` and sweeps never trust results computed by other code, libraries or configuration.

A finished cell carries the fingerprint of what computed it (``experiments.fingerprint``); a
changed fingerprint makes the cell stale, and `qolo regress` computes afresh unless ``--resume``.
The behaviour change is injected the way a code change arrives: a ``sitecustomize`` on
PYTHONPATH that lowers ``min_clearance_m`` by 0.5 m in every episode.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from experiments import fingerprint as fp
from experiments.regress import load_suite, run_regress
from experiments.sweep import load_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[2]

SCENARIO = """
name = "stale_probe"
duration_s = 1.5
[robot]
start = [0.0, 0.0, 0.0]
[goal]
position = [3.0, 0.0]
[[obstacles]]
shape = "circle"
center = [1.5, 0.9]
radius_m = 0.3
[pipeline]
perception_source = "ground_truth"
[pipeline.control]
controller = "go_to_goal"
[pipeline.planning]
attractor = "goal"
"""

SUITE = """
name = "stale"
seeds = 2
[[cases]]
scenario = "probe.toml"
"""

SHIM = """
# Lowers every episode's min_clearance_m by 0.5 m: a behaviour change that is not in the tree.
import experiments.metrics as _m

_summary = _m.MetricsRecorder.summary


def _lowered(self, *args, **kwargs):
    out = _summary(self, *args, **kwargs)
    if out.get("min_clearance_m") is not None:
        out["min_clearance_m"] -= 0.5
    return out


_m.MetricsRecorder.summary = _lowered
"""


def _suite(tmp: Path) -> Path:
    (tmp / "probe.toml").write_text(SCENARIO)
    (tmp / "suite.toml").write_text(SUITE)
    return tmp / "suite.toml"


def _qolo(args, shim: Path = None):
    path = [str(ROOT)] + ([str(shim)] if shim else [])
    env = dict(os.environ, MUJOCO_GL="egl", PYTHONPATH=os.pathsep.join(path))
    return subprocess.run([sys.executable, "-m", "experiments.cli", *args], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


def _attempts(out: Path) -> list:
    return sorted(json.loads(p.read_text())["attempt"] for p in out.glob("runs/*/cells/*/cell.json"))


def test_code_change_behind_a_reused_output_folder_fails_the_gate(tmp_path):
    suite, out = _suite(tmp_path), tmp_path / "out"
    shim = tmp_path / "shim"
    shim.mkdir()
    (shim / "sitecustomize.py").write_text(SHIM)
    common = ["regress", str(suite), "--out", str(out), "--workers", "0", "--quiet"]
    r = _qolo(common + ["--update"])
    assert r.returncode == 0, r.stderr
    r = _qolo(common + ["--resume"])  # same code: both runs reused, the gate passes
    assert r.returncode == 0, r.stderr + r.stdout
    assert _attempts(out) == [1, 1]
    r = _qolo(common + ["--resume"], shim=shim)  # changed code: stale runs recomputed, caught
    assert r.returncode == 1, r.stderr + r.stdout
    assert "min_clearance_m" in r.stdout and "regression" in r.stdout
    assert _attempts(out) == [2, 2]


def test_regress_computes_afresh_unless_resumed(tmp_path):
    suite = load_suite(str(_suite(tmp_path)))
    out = tmp_path / "out"
    run_regress(suite, out, update=True, workers=0)
    assert _attempts(out) == [1, 1]
    res = run_regress(suite, out, workers=0)
    assert not res.regressions and _attempts(out) == [2, 2]
    res = run_regress(suite, out, workers=0, resume=True)
    assert not res.regressions and _attempts(out) == [2, 2]


def counting_cell(params, seed):
    return {"value": float(params["x"]) * 10 + seed}


counting_cell.metric_names = ("value",)


def test_sweep_recomputes_cells_of_other_library_versions(tmp_path, monkeypatch, caplog):
    spec = tmp_path / "fn.toml"
    spec.write_text(textwrap.dedent("""
        name = "fp"
        kind = "function"
        function = "tests.regression.test_regress_fingerprint:counting_cell"
        seeds = [0, 1]
        [grid]
        x = [1, 2]
    """))
    first = run_sweep(load_sweep(spec), tmp_path / "out", workers=0)
    assert len(first.executed) == 4 and not first.stale
    again = run_sweep(load_sweep(spec), tmp_path / "out", workers=0)
    assert len(again.skipped) == 4 and not again.executed
    upgraded = fp._versions() + (("numpy-next", "99.0"),)  # as after `pip install -U numpy`
    monkeypatch.setattr(fp, "_versions", lambda: upgraded)
    with caplog.at_level(logging.WARNING, logger="experiments.sweep"):
        after = run_sweep(load_sweep(spec), tmp_path / "out", workers=0)
    assert len(after.stale) == 4 and len(after.executed) == 4 and not after.skipped
    assert "4 finished cells are stale" in caplog.text
    cells = [json.loads(p.read_text()) for p in (tmp_path / "out" / "cells").glob("*/cell.json")]
    assert all(c["attempt"] == 2 for c in cells)


def test_source_digest_follows_file_contents_not_times(tmp_path):
    for top in fp.SOURCE_DIRS:
        shutil.copytree(ROOT / top, tmp_path / top,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    base = fp.source_digest.__wrapped__(tmp_path)
    target = tmp_path / "pipeline" / "types.py"
    os.utime(target, (1, 1))  # touched: same contents, same digest
    assert fp.source_digest.__wrapped__(tmp_path) == base
    (tmp_path / "experiments" / "suites" / "x.baseline.json").write_text("{}")  # an output
    assert fp.source_digest.__wrapped__(tmp_path) == base
    target.write_text(target.read_text() + "\n# edited\n")
    assert fp.source_digest.__wrapped__(tmp_path) != base
    assert fp.fingerprint("{}") != fp.fingerprint('{"a":1}')


@pytest.mark.parametrize("pkg", ["mujoco", "numpy", "scipy", "casadi", "scikit-learn", "numba"])
def test_locked_numerics_packages_are_in_the_fingerprint(pkg):
    assert pkg in fp.library_versions()


def test_the_crowd_kernel_path_is_in_the_fingerprint(monkeypatch):
    # Compiled and numpy crowd kernels agree to round-off, not bit for bit: a cell computed on one
    # path is not reused for the other.
    monkeypatch.setenv("QOLO_KERNELS", "numpy")
    on_numpy = fp.fingerprint("{}")
    monkeypatch.setenv("QOLO_KERNELS", "numba")
    assert fp.fingerprint("{}") != on_numpy
    assert "numba" in fp.library_versions()
