"""The rerun recording: a default blueprint, static scene geometry logged once, per-step data in
columns (chunk count within 10× of rerun's own lower bound)."""

import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from experiments.config import list_scenarios, parse_scenario
from experiments.runner import run_episode


def _rerun_cli() -> str:
    beside = Path(sys.executable).with_name("rerun")  # the CLI that rerun-sdk installs in the venv
    exe = str(beside) if beside.exists() else shutil.which("rerun")
    if exe is None:
        pytest.skip("the rerun CLI (rerun-sdk) is not on PATH")
    return exe


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """3 s of the static-ellipses scenario (walls of the map: three ellipses)."""
    data = tomllib.loads(list_scenarios()["thesis_ch6_static_ellipses"].read_text())
    data["duration_s"] = 3.0
    out = tmp_path_factory.mktemp("rec")
    res = run_episode(parse_scenario(data, "ellipses"), seed=0, out_dir=out, video=False, rerun=True)
    return res.recording


def _stats(path) -> str:
    r = subprocess.run([_rerun_cli(), "rrd", "stats", str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_recording_chunks_are_within_ten_times_the_lower_bound(recording):
    out = _stats(recording)
    bounds = [int(b) for b in re.findall(r"theoretical lower bound:\s*(\d+)", out)]
    effective = [int(e) for e in re.findall(r"effective:\s*(\d+)", out)]
    assert bounds and len(bounds) == len(effective), out
    for lb, eff in zip(bounds, effective):
        assert eff <= 10 * lb, (eff, lb)


def test_recording_carries_a_blueprint_and_the_static_scene(recording):
    out = _stats(recording)
    entities = dict(re.findall(r"^(/\S+): (\d+)$", out, flags=re.M))
    assert "/viewport" in entities  # the blueprint's root container
    views = [e for e in entities if re.fullmatch(r"/view/[0-9a-f-]+", e)]
    assert len(views) == 6, views  # map, 3-D, three time series, event log
    for static in ("/world/static/obstacles", "/map/static/walls", "/world/robot/body"):
        assert entities.get(static) == "1", (static, entities.get(static))
    for series in ("/commands/v", "/errors/min_clearance_m", "/timing/planning_ms", "/map/scan",
                   "/world/pedestrians", "/map/horizon"):
        assert series in entities, series
    r = subprocess.run([_rerun_cli(), "rrd", "verify", str(recording)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
