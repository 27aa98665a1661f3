"""Ctrl-C on `qolo sweep` and `qolo regress`: the first SIGINT stops the run within a bounded
wait, keeps the finished cells (verifiable, reused by the next run), and exits 130."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HANG_GUARD_S = 60  # not a speed assertion: a sweep that ignores Ctrl-C would never exit


def nap_cell(params, seed):
    """A function cell that takes a moment, so the sweep is mid-run when interrupted."""
    time.sleep(0.02)
    return {"value": float(params["x"]) + seed}


nap_cell.metric_names = ("value",)


def _spec(tmp: Path, cells: int) -> Path:
    spec = tmp / "big.toml"
    spec.write_text(textwrap.dedent(f"""
        name = "big"
        kind = "function"
        function = "tests.regression.test_sweep_interrupt:nap_cell"
        seeds = 10
        [grid]
        x = {{ arange = [0, {cells // 10}, 1] }}
    """))
    return spec


def _finished(out: Path) -> list:
    cells = out / "cells"
    return [d for d in cells.iterdir() if not d.name.startswith(".")] if cells.is_dir() else []


def _interrupt(argv, out: Path, signals: int = 1) -> subprocess.CompletedProcess:
    """Start ``qolo ARGV``, wait for its first finished cell, send SIGINT (``signals`` times,
    50 ms apart) and wait for the exit (at most HANG_GUARD_S)."""
    env = dict(os.environ, MUJOCO_GL="egl", PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "experiments.cli", *argv], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 600  # start-up: expanding and validating every cell
        while not _finished(out) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()
        for i in range(signals):
            if i:
                time.sleep(0.05)
            proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=HANG_GUARD_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return subprocess.CompletedProcess(argv, proc.returncode, stdout, stderr)


def _check_consistent(spec: Path, out: Path) -> None:
    """What the interrupted sweep left verifies as finished cells: a re-run would reuse them."""
    from experiments.sweep import expand_cells, load_sweep
    from experiments.sweep_cells import verify_cell

    by_dir = {c.dirname: c for c in expand_cells(load_sweep(spec))}
    left = _finished(out)
    assert left
    assert all(verify_cell(out / "cells", by_dir[d.name]) is None for d in left)


def test_ctrl_c_stops_a_sweep_and_exits_130(tmp_path):
    spec, out = _spec(tmp_path, 1_000), tmp_path / "out"
    r = _interrupt(["sweep", str(spec), "--out", str(out), "--quiet", "--workers", "2"], out)
    assert r.returncode == 130, r.stderr
    assert r.stderr.strip().splitlines() == ["qolo: interrupted"]
    _check_consistent(spec, out)


def test_two_quick_ctrl_c_still_exit_130(tmp_path):
    spec, out = _spec(tmp_path, 1_000), tmp_path / "out"
    r = _interrupt(["sweep", str(spec), "--out", str(out), "--quiet", "--workers", "2"], out,
                   signals=2)
    assert r.returncode == 130, r.stderr
    _check_consistent(spec, out)


@pytest.mark.slow
def test_ctrl_c_stops_a_100000_cell_sweep(tmp_path):
    spec, out = _spec(tmp_path, 100_000), tmp_path / "out"
    r = _interrupt(["sweep", str(spec), "--out", str(out), "--quiet", "--workers", "2"], out)
    assert r.returncode == 130, r.stderr
    _check_consistent(spec, out)


def test_ctrl_c_stops_regress_and_exits_130(tmp_path):
    (tmp_path / "probe.toml").write_text(textwrap.dedent("""
        name = "interrupt_probe"
        duration_s = 1.0
        [robot]
        start = [0.0, 0.0, 0.0]
        [goal]
        position = [3.0, 0.0]
        [pipeline]
        perception_source = "ground_truth"
        [pipeline.control]
        controller = "go_to_goal"
        [pipeline.planning]
        attractor = "goal"
    """))
    (tmp_path / "suite.toml").write_text(
        'name = "interrupt"\nseeds = 20\n[[cases]]\nscenario = "probe.toml"\n')
    out = tmp_path / "out"
    r = _interrupt(["regress", str(tmp_path / "suite.toml"), "--update", "--out", str(out),
                    "--quiet", "--workers", "2"], out / "runs" / "interrupt_probe")
    assert r.returncode == 130, r.stderr
    assert not (tmp_path / "interrupt.baseline.json").exists()  # nothing half-written
