"""No output is written through a link: a symbolic link planted where a run's lock, a sweep's
lock, a scratch file or a run folder belongs is refused (exit 2, one line naming it), its target
is left untouched and nothing is written."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from experiments.cli import main
from experiments.io import FolderLock, UnsafeOutputError, atomic_dir, atomic_write_text
from tests.regression.test_run_folder import SCENARIO
from tests.regression.test_sweep import _function_spec


@pytest.fixture()
def scenario(tmp_path) -> Path:
    p = tmp_path / "folder_probe.toml"
    p.write_text(SCENARIO, encoding="utf-8")
    return p


@pytest.fixture()
def victim(tmp_path) -> Path:
    """A file outside every output folder that a planted link points at."""
    p = tmp_path / "victim.txt"
    p.write_text("precious\n", encoding="utf-8")
    return p


def _refused(capsys, code: int, needle: Path) -> str:
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert str(needle) in err and "link" in err, err
    return err


def _files(folder: Path) -> list:
    return sorted(p for p in folder.rglob("*") if p.is_file() and not p.is_symlink())


def _run(scenario: Path, out: Path) -> int:
    return main(["run", str(scenario), "--out", str(out), "--quiet", "--no-rerun"])


def test_a_link_at_a_run_lock_is_refused_and_its_target_untouched(scenario, tmp_path, victim,
                                                                  capsys):
    parent = tmp_path / "out" / "folder_probe"
    parent.mkdir(parents=True)
    lock = parent / ".0.lock"
    lock.symlink_to(victim)
    _refused(capsys, _run(scenario, tmp_path / "out"), lock)
    assert victim.read_text() == "precious\n"
    assert lock.is_symlink() and _files(parent) == []


def test_a_dangling_link_at_a_run_lock_creates_nothing(scenario, tmp_path, capsys):
    parent = tmp_path / "out" / "folder_probe"
    parent.mkdir(parents=True)
    lock = parent / ".0.lock"
    target = tmp_path / "created_by_the_link"
    lock.symlink_to(target)
    _refused(capsys, _run(scenario, tmp_path / "out"), lock)
    assert not target.exists() and _files(parent) == []


def test_a_hard_link_at_a_lock_is_not_truncated(tmp_path, victim):
    run = tmp_path / "run"
    os.link(victim, tmp_path / ".run.lock")
    with pytest.raises(UnsafeOutputError, match=r"\.run\.lock"):
        FolderLock(run).acquire()
    assert victim.read_text() == "precious\n"


def test_a_symlinked_run_folder_is_refused_and_leaves_no_scratch(scenario, tmp_path, capsys):
    parent = tmp_path / "out" / "folder_probe"
    parent.mkdir(parents=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "keep.txt").write_text("mine", encoding="utf-8")
    (parent / "0").symlink_to(elsewhere, target_is_directory=True)
    _refused(capsys, _run(scenario, tmp_path / "out"), parent / "0")
    assert sorted(p.name for p in parent.iterdir()) == ["0"]  # no .0.new-*, no lock left
    assert sorted(p.name for p in elsewhere.iterdir()) == ["keep.txt"]


def test_atomic_dir_refuses_a_link_before_the_block_runs(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "run").symlink_to(tmp_path / "real", target_is_directory=True)
    entered = []
    with pytest.raises(UnsafeOutputError, match="output folder"):
        with atomic_dir(tmp_path / "run"):
            entered.append(True)
    assert entered == [] and sorted(p.name for p in tmp_path.iterdir()) == ["real", "run"]


def test_a_link_at_a_sweep_lock_is_refused(tmp_path, victim, capsys):
    spec = _function_spec(tmp_path, xs=[0], seeds=[0])
    out = tmp_path / "sw"
    out.mkdir()
    (out / ".sweep.lock").symlink_to(victim)
    _refused(capsys, main(["sweep", str(spec), "--out", str(out), "--quiet", "--workers", "0"]),
             out / ".sweep.lock")
    assert victim.read_text() == "precious\n" and _files(out) == []


def test_a_link_at_the_sweep_scratch_json_is_refused_and_sweep_json_stays_a_file(tmp_path, victim,
                                                                                 capsys):
    spec = _function_spec(tmp_path, xs=[0], seeds=[0])
    out = tmp_path / "sw"
    out.mkdir()
    (out / ".sweep.tmp.json").symlink_to(victim)
    _refused(capsys, main(["sweep", str(spec), "--out", str(out), "--quiet", "--workers", "0"]),
             out / ".sweep.tmp.json")
    assert victim.read_text() == "precious\n"
    assert not (out / "sweep.json").is_symlink() and (out / ".sweep.tmp.json").is_symlink()


def test_an_atomic_write_replaces_a_dead_writers_scratch_file_but_not_a_link(tmp_path, victim):
    target = tmp_path / "a.txt"
    (tmp_path / ".a.tmp.txt").write_text("left by a writer that died", encoding="utf-8")
    atomic_write_text(target, "new\n")
    assert target.read_text() == "new\n" and not (tmp_path / ".a.tmp.txt").exists()
    (tmp_path / ".a.tmp.txt").symlink_to(victim)
    with pytest.raises(UnsafeOutputError, match=r"\.a\.tmp\.txt"):
        atomic_write_text(target, "through the link\n")
    assert victim.read_text() == "precious\n" and target.read_text() == "new\n"


def test_an_output_that_is_a_link_is_replaced_by_a_file_not_written_through(tmp_path, victim):
    (tmp_path / "metrics.json").symlink_to(victim)
    atomic_write_text(tmp_path / "metrics.json", "{}\n")
    assert not (tmp_path / "metrics.json").is_symlink()
    assert victim.read_text() == "precious\n"


@pytest.mark.parametrize("plant", [os.mkfifo, os.mkdir])
def test_a_lock_that_is_not_a_regular_file_is_refused(tmp_path, plant):
    plant(tmp_path / ".run.lock")
    with pytest.raises(UnsafeOutputError, match=r"\.run\.lock: is (a link or )?not a regular"):
        FolderLock(tmp_path / "run").acquire()
    assert not (tmp_path / "run").exists()
