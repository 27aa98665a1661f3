"""A run folder always holds one complete run: built aside and swapped in whole, one writer at a
time, nothing left from an earlier run or a writer that died."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

from experiments import io
from experiments.cli import main
from experiments.io import FolderBusyError, FolderLock, atomic_dir

ROOT = Path(__file__).resolve().parents[2]

SCENARIO = """
name = "folder_probe"
duration_s = 0.5
[robot]
start = [0.0, -0.5, 0.0]
[goal]
position = [10.0, 0.0]
[pipeline]
perception_source = "ground_truth"
[pipeline.control]
controller = "go_to_goal"
[pipeline.planning]
attractor = "goal"
"""


@pytest.fixture()
def scenario(tmp_path) -> Path:
    p = tmp_path / "folder_probe.toml"
    p.write_text(SCENARIO, encoding="utf-8")
    return p


def _snapshot(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _hidden(parent: Path) -> list:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


def test_rerun_replaces_the_whole_folder_no_stale_files(scenario, tmp_path):
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 0
    run = out / "folder_probe" / "0"
    assert (run / "recording.rrd").is_file()
    (run / "stray.txt").write_text("left by someone", encoding="utf-8")
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-rerun"]) == 0
    assert sorted(p.name for p in run.iterdir()) == ["config.toml", "metrics.json", "trajectory.npz"]
    assert _hidden(run.parent) == []  # no lock file, no scratch folder
    assert f"qolo run {run / 'config.toml'}" in (run / "config.toml").read_text()


def test_concurrent_writer_is_refused_and_writes_nothing(scenario, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 0
    run = out / "folder_probe" / "0"
    before = _snapshot(run)
    capsys.readouterr()
    with FolderLock(run):  # another writer of the same folder
        assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-rerun"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "another process" in err[0] and str(run) in err[0]
        assert _hidden(run.parent) == [".0.lock"]
    assert _snapshot(run) == before and _hidden(run.parent) == []


def test_two_simultaneous_runs_leave_one_complete_run(scenario, tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "experiments.cli", "run", str(scenario), "--out", str(out), "--quiet"]
    procs = [subprocess.Popen(cmd + extra, cwd=ROOT, env=_env(), stderr=subprocess.PIPE, text=True)
             for extra in ([], ["--no-rerun"])]
    codes = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    assert all(c in (0, 2) for c, _ in codes) and any(c == 0 for c, _ in codes), codes
    for c, err in codes:
        if c == 2:
            assert "another process" in err and len(err.strip().splitlines()) == 1
    run = out / "folder_probe" / "0"
    names = sorted(p.name for p in run.iterdir())
    assert names in (["config.toml", "metrics.json", "recording.rrd", "trajectory.npz"],
                     ["config.toml", "metrics.json", "trajectory.npz"])
    assert _hidden(run.parent) == []


def test_sigkill_during_the_final_writes_keeps_the_previous_run(scenario, tmp_path):
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-rerun"]) == 0
    run = out / "folder_probe" / "0"
    before = _snapshot(run)
    # The second run has written its recording, trajectory and config when it is killed while
    # writing metrics.json.
    killer = textwrap.dedent(f"""
        import os, signal, sys
        import experiments.runner as runner
        real = runner.atomic_write_json
        def dying(path, obj, *args, **kwargs):
            if path.name == "metrics.json":
                os.kill(os.getpid(), signal.SIGKILL)
            real(path, obj, *args, **kwargs)
        runner.atomic_write_json = dying
        from experiments.cli import main
        sys.exit(main(["run", {str(scenario)!r}, "--out", {str(out)!r}, "--quiet"]))
    """)
    proc = subprocess.run([sys.executable, "-c", killer], cwd=ROOT, env=_env(), timeout=300)
    assert proc.returncode == -9
    assert _snapshot(run) == before  # the old run, whole: no new recording beside old metrics
    assert any(n.startswith(".0.new-") for n in _hidden(run.parent))  # the dead run's scratch
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 0
    assert (run / "recording.rrd").is_file() and _hidden(run.parent) == []


def test_failing_run_leaves_the_previous_folder_untouched(tmp_path):
    final = tmp_path / "run"
    with atomic_dir(final) as d:
        (d / "a.txt").write_text("first", encoding="utf-8")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_dir(final) as d:
            (d / "b.txt").write_text("second", encoding="utf-8")
            raise RuntimeError("boom")
    assert _snapshot(final) == {"a.txt": b"first"} and _hidden(tmp_path) == []


def test_replace_without_exchange_support(tmp_path, monkeypatch):
    monkeypatch.setattr(io, "_exchange", lambda a, b: False)
    final = tmp_path / "run"
    for text in ("first", "second"):
        with atomic_dir(final) as d:
            (d / f"{text}.txt").write_text(text, encoding="utf-8")
    assert _snapshot(final) == {"second.txt": b"second"} and _hidden(tmp_path) == []


def test_lock_is_exclusive_and_leaves_no_file(tmp_path):
    target = tmp_path / "run"
    with FolderLock(target):
        with pytest.raises(FolderBusyError, match="another process"):
            FolderLock(target).acquire()
    assert not (tmp_path / ".run.lock").exists()
    (tmp_path / ".run.lock").write_text("12345\n")  # left by a writer killed holding it
    with FolderLock(target):
        pass
    assert _hidden(tmp_path) == []


def _leaves(out: Path) -> list:
    return sorted(p.name for p in (out / "folder_probe").iterdir())


def test_a_run_with_overrides_never_replaces_the_plain_run(scenario, tmp_path):
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-rerun"]) == 0
    plain = _snapshot(out / "folder_probe" / "0")
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-rerun",
                 "--set", "duration_s=0.3"]) == 0
    leaves = _leaves(out)
    assert len(leaves) == 2 and leaves[0] == "0" and re.fullmatch(r"0-[0-9a-f]{8}", leaves[1]), leaves
    assert _snapshot(out / "folder_probe" / "0") == plain
    tagged = out / "folder_probe" / leaves[1]
    assert tomllib.loads((tagged / "config.toml").read_text())["duration_s"] == 0.3
    # The same override set spelt otherwise is the same configuration: the same folder.
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-rerun",
                 "--set", "duration_s=0.30"]) == 0
    assert _leaves(out) == leaves
    # An override that restates the file's value changes nothing: the plain run's folder.
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-rerun",
                 "--set", "duration_s=0.5"]) == 0
    assert _leaves(out) == leaves
    # Replayed from its own config.toml, the run of the overrides finds its folder again.
    assert main(["run", str(tagged / "config.toml"), "--out", str(out), "--quiet", "--no-rerun"]) == 0
    assert _leaves(out) == leaves
    assert tomllib.loads((out / "folder_probe" / "0" / "config.toml").read_text())["duration_s"] == 0.5


def test_figures_of_a_run_are_redrawn_when_the_run_is_repeated(scenario, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-rerun"]) == 0
    run = out / "folder_probe" / "0"
    assert main(["figures", str(run)]) == 0
    made = sorted(p.name for p in (run / "figures").iterdir())
    assert "run_scene.png" in made
    (run / "figures" / "run_scene.png").write_bytes(b"figure of the earlier run")
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-rerun"]) == 0
    assert sorted(p.name for p in (run / "figures").iterdir()) == made
    assert (run / "figures" / "run_scene.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # drawn anew
    capsys.readouterr()


@pytest.mark.parametrize("odd", ["\x01", "\x7f", "\r", "\u2028", "\x1b[2J", "\udcff"])
def test_a_run_with_control_characters_in_its_paths_replays(tmp_path, odd):
    # The output root and the scenario's folder are quoted in config.toml's header comments:
    # escaped there, the file stays valid TOML and `qolo run <run>/config.toml` reproduces it.
    src = tmp_path / f"in{odd}put"
    src.mkdir()
    (src / "folder_probe.toml").write_text(SCENARIO, encoding="utf-8")
    out = tmp_path / f"out{odd}"
    assert main(["run", str(src / "folder_probe.toml"), "--out", str(out), "--quiet",
                 "--no-rerun"]) == 0
    config = out / "folder_probe" / "0" / "config.toml"
    text = config.read_text(encoding="utf-8")
    assert odd not in text and "qolo run" in text
    again = tmp_path / "again"
    assert main(["run", str(config), "--out", str(again), "--quiet", "--no-rerun"]) == 0
    import numpy as np

    with np.load(out / "folder_probe" / "0" / "trajectory.npz") as a, \
            np.load(again / "folder_probe" / "0" / "trajectory.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for k in ("pose", "twist", "command", "peds"):  # the replay is the same run
            np.testing.assert_array_equal(a[k], b[k])


def test_a_surrogate_in_a_set_string_is_refused_before_the_run(scenario, tmp_path, capsys):
    # A command line that is not UTF-8 would make config.toml unwritable at the end of the run.
    code = main(["run", str(scenario), "--out", str(tmp_path / "out"), "--quiet", "--no-rerun",
                 "--set", "description=caf\udce9"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "description" in err and "UTF-8" in err, err
    assert not (tmp_path / "out").exists()
