"""Every ``qolo`` command refuses a bad argument the same way: exit 2, one line on stderr naming
what was wrong, and nothing written (run in a fresh working directory, as a user would)."""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: (arguments, a word the one line must contain)
BAD = [
    (["run", "no_such_scenario"], "no_such_scenario"),
    (["run", "demo_crowd_follow", "--seed", "-1"], "seed"),
    (["demo", "--set", "robot.v_max_mps=-1"], "robot.v_max_mps"),
    (["config"], "SCENARIO"),
    (["scenarios", "--bogus"], "--bogus"),
    (["figures", "no_such_folder"], "no_such_folder"),
    (["figures", "empty"], "empty"),
    (["sweep", "no_such_sweep"], "no_such_sweep"),
    (["sweep", "baselines", "--workers", "-1"], "--workers"),
    (["regress", "no_such_suite"], "no_such_suite"),
    (["regress", "--workers", "two"], "--workers"),
    (["bench", "--quick", "--json", "empty"], "--json"),
    (["soak", "--steps", "5", "--seed", "-3"], "--seed"),
    (["soak", "--steps", "0"], "--steps"),
    (["soak", "--steps", "many"], "--steps"),
    (["view", "demo_crowd_follow", "--speed", "0"], "--speed"),
    (["run", "demo_crowd_follow", "--out", "a_file"], "--out"),
    (["figures", "--out", "a_file"], "--out"),
    (["sweep", "baselines", "--out", "a_file"], "--out"),
    (["nonsense"], "nonsense"),
]


def _tree(folder: Path) -> list:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.parametrize("argv,needle", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_argument_exits_2_with_one_line_and_writes_nothing(tmp_path, argv, needle):
    (tmp_path / "empty").mkdir()  # an existing folder that is neither a run nor a sweep
    (tmp_path / "a_file").write_text("not a folder", encoding="utf-8")
    before = _tree(tmp_path)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
    r = subprocess.run([sys.executable, "-m", "experiments.cli", *argv], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=180)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert len(err) == 1 and "Traceback" not in r.stderr, r.stderr
    assert err[0].startswith("qolo") and needle in err[0], err[0]
    assert r.stdout == ""
    assert _tree(tmp_path) == before  # no runs/, no soak.json, no figures/


def test_soak_refuses_a_negative_seed_before_writing_a_report(tmp_path):
    from experiments.schema import ScenarioError
    from experiments.soak import run_soak

    with pytest.raises(ScenarioError, match="--seed"):
        run_soak(steps=5, seed=-3, out_dir=tmp_path / "soak")
    assert not (tmp_path / "soak").exists()


_COMMAND = re.compile(r"qolo\s+([a-z]+)([^`|#\n]*)")


def _unknown_options(text: str) -> list:
    """``qolo <command> ... --option`` mentions in ``text`` whose option that command lacks."""
    from experiments.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    bad = []
    for m in _COMMAND.finditer(text):
        parser = sub.choices.get(m.group(1))
        if parser is None:
            continue
        for opt in re.findall(r"(?<![\w-])(--[a-z][a-z-]*)", m.group(2)):
            if opt not in parser._option_string_actions:
                bad.append(f"qolo {m.group(1)} {opt}")
    return bad


def test_the_option_check_finds_an_option_a_command_lacks():
    assert _unknown_options("Fig. 6.16: qolo figures --sweep DIR, `qolo run X --seed 3`") == \
        ["qolo figures --sweep"]


def test_readme_docs_and_shipped_files_name_only_options_that_exist():
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
             *sorted((ROOT / "experiments").rglob("*.toml")), *sorted((ROOT / "experiments").glob("*.py"))]
    bad = [f"{f.relative_to(ROOT)}: {b}" for f in files
           for b in _unknown_options(f.read_text(encoding="utf-8"))]
    assert bad == []
