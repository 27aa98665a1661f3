"""The architecture's import contract: the contracts of pyproject.toml ``[tool.importlinter]``
(the one definition) hold, checked by import-linter (``lint-imports``)."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_top_level_packages_are_ours():
    import crowd_models
    import experiments
    import pipeline
    import sim

    for mod in (sim, pipeline, experiments, crowd_models):
        assert Path(mod.__file__).resolve().is_relative_to(ROOT), mod.__file__


def test_import_linter_contracts_hold():
    exe = shutil.which("lint-imports") or str(Path(sys.executable).parent / "lint-imports")
    r = subprocess.run([exe], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
