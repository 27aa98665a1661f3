"""The architecture: pipeline never imports the simulator or the logging/rendering stack."""

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN_IN_PIPELINE = {"mujoco", "rerun", "mediapy", "dm_control", "sim", "experiments"}


def _imports(pkg):
    for path in (ROOT / pkg).rglob("*.py"):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    yield path, a.name
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                yield path, node.module


def test_pipeline_imports_no_simulator_rerun_or_mediapy():
    bad = [(p, m) for p, m in _imports("pipeline") if m.split(".")[0] in FORBIDDEN_IN_PIPELINE]
    assert not bad, bad


def test_sim_imports_only_the_contracts_from_pipeline():
    bad = [(p, m) for p, m in _imports("sim")
           if (m.split(".")[0] == "pipeline" and m != "pipeline.types") or m.split(".")[0] == "experiments"]
    assert not bad, bad


def test_top_level_packages_are_ours():
    import experiments
    import pipeline
    import sim

    for mod in (sim, pipeline, experiments):
        assert Path(mod.__file__).resolve().is_relative_to(ROOT), mod.__file__


def test_import_linter_contracts_hold():
    exe = shutil.which("lint-imports") or str(Path(sys.executable).parent / "lint-imports")
    r = subprocess.run([exe], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
