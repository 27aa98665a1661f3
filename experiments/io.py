"""Atomic writes: files and whole folders are built under a temporary name beside the target, then renamed.

An interrupted run never leaves a half-written file: the target is either absent, the previous
version, or complete.  ``atomic_path`` is the one definition for a file, ``atomic_dir`` for a
folder (a run folder, a sweep cell): it holds the folder's lock (:class:`FolderLock`, refusing a
concurrent writer), builds the new folder in a scratch sibling, and swaps it into place as a whole
(``renameat2(RENAME_EXCHANGE)`` where the kernel has it), so the folder always holds exactly one
complete run and nothing left from an earlier one.  Scratch folders of dead writers are removed by
the next writer of the same folder.

JSON is written strict (RFC 8259, what every reader accepts): ``dumps_json`` maps every non-finite
number (NaN, ±inf, numpy's too) to ``null`` and refuses anything else JSON cannot hold
(``allow_nan=False``), so ``metrics.json`` and every other JSON file of a run reads back with
strict parsers; ``null`` means "not measured / not finite" as it does in the metrics.

Nothing is written through a link: a lock is opened ``O_NOFOLLOW`` (and must be a regular file
with one name), a scratch file is created ``O_EXCL | O_NOFOLLOW`` and checked to be that same
file before it is renamed, and a folder to be replaced must not be a symbolic link.  A link
planted where one of them belongs is refused (:class:`UnsafeOutputError`, exit 2) and left as it
is; only the last component is checked, so ``runs/`` itself may be a link to another disk.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import errno
import fcntl
import json
import math
import os
import re
import shutil
import stat
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

import numpy as np

__all__ = ["atomic_path", "atomic_write_text", "atomic_savefig", "atomic_savez", "atomic_write_json", "dumps_json",
           "strict_json", "atomic_dir", "replace_dir", "FolderLock", "FolderBusyError",
           "UnsafeOutputError", "clean_scratch"]


class UnsafeOutputError(RuntimeError):
    """A link (or another file than expected) is where a lock, a scratch file or an output
    folder belongs: writing there would write into whatever it points to."""


def _refuse(path: Path, what: str, why: str = "is a symbolic link") -> UnsafeOutputError:
    return UnsafeOutputError(f"{path}: {why} where {what} belongs; qolo does not write through "
                             "links (remove it, or choose another --out)")


def _create_scratch(tmp: Path) -> int:
    """Create ``tmp`` as a new empty regular file (never through a link); its inode number.

    A regular file left by a writer that died is replaced; a link is refused."""
    for _ in range(2):
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC,
                         0o644)
        except FileExistsError:
            if not stat.S_ISREG(os.lstat(tmp).st_mode):
                raise _refuse(tmp, "a scratch file", "is a link or not a regular file") from None
            tmp.unlink()  # a dead writer's leftover (same name, regular file)
            continue
        try:
            return os.fstat(fd).st_ino
        finally:
            os.close(fd)
    raise _refuse(tmp, "a scratch file", "keeps reappearing")


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix, hidden) to write; renamed onto ``path`` when
    the block completes, removed when it raises."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    ino = _create_scratch(tmp)  # the caller's open(tmp, "w") then truncates this very file
    try:
        yield tmp
        st = os.lstat(tmp)
        if not stat.S_ISREG(st.st_mode) or st.st_ino != ino:  # swapped for a link meanwhile
            raise _refuse(tmp, "a scratch file", "was replaced while being written")
        os.replace(tmp, path)  # renames onto ``path`` itself: a link there is replaced, not followed
    finally:
        with contextlib.suppress(FileNotFoundError):
            if os.lstat(tmp).st_ino == ino:
                tmp.unlink()


def atomic_write_text(path: Path, text: str) -> None:
    """``path.write_text(text)`` (UTF-8), atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_savefig(fig: Any, path: Path, **kwargs: Any) -> None:
    """``fig.savefig(path, **kwargs)`` (a matplotlib figure; the format from the suffix),
    atomically."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kwargs)


def atomic_savez(path: Path, **arrays: Any) -> None:
    """``numpy.savez_compressed(path, **arrays)``, atomically."""
    with atomic_path(path) as tmp:
        np.savez_compressed(tmp, **arrays)


def strict_json(obj: Any) -> Any:
    """``obj`` with every non-finite float as ``None``, numpy scalars and arrays as Python numbers
    and lists, tuples as lists and dataclasses as dicts (the values strict JSON can hold)."""
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict_json(obj.tolist())
    if isinstance(obj, np.generic):
        return strict_json(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return strict_json(dataclasses.asdict(obj))
    return obj


def dumps_json(obj: Any, indent: Optional[int] = 2, sort_keys: bool = True,
               default: Optional[Callable[[Any], Any]] = None) -> str:
    """Strict JSON text of ``obj`` (:func:`strict_json`; ``allow_nan=False``)."""
    return json.dumps(strict_json(obj), indent=indent, sort_keys=sort_keys, allow_nan=False,
                      default=default)


def atomic_write_json(path: Path, obj: Any, indent: Optional[int] = 2, sort_keys: bool = True,
                      default: Optional[Callable[[Any], Any]] = None) -> None:
    """:func:`dumps_json` of ``obj`` (and a final newline) to ``path``, atomically."""
    atomic_write_text(path, dumps_json(obj, indent, sort_keys, default) + "\n")


# --------------------------------------------------------------------------- whole folders
class FolderBusyError(RuntimeError):
    """Another process holds the lock of the folder to be written."""


class FolderLock:
    """An exclusive ``fcntl.flock`` on ``.<name>.lock`` beside ``target``, refused (not waited
    for) when another process holds it.

    The kernel releases the lock when its holder dies (even by SIGKILL); the file is removed on
    release, and an acquirer that locked a file removed meanwhile retries on the new one.
    """

    def __init__(self, target: Path) -> None:
        self.target = Path(target)
        self.path = self.target.with_name(f".{self.target.name}.lock")
        self._fd: Optional[int] = None

    def acquire(self) -> FolderLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC,
                             0o644)
            except OSError as exc:
                if exc.errno in (errno.ELOOP, errno.EISDIR, errno.ENXIO):
                    raise _refuse(self.path, "a lock", "is a link or not a regular file") from None
                raise
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode) or st.st_nlink > 1:  # a FIFO, a device, a hard link
                os.close(fd)
                raise _refuse(self.path, "a lock", "is not a regular file of its own")
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise FolderBusyError(
                    f"{self.target}: another process (pid {holder}) is writing this folder "
                    f"(lock {self.path}); wait for it to finish or choose another --out") from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
                self._fd = fd
                return self
            os.close(fd)  # the previous holder removed the file after we opened it: retry

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)  # while still holding it: nobody can be using this inode
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()


def _scratch_pattern(target: Path) -> re.Pattern[str]:
    return re.compile(rf"\.{re.escape(target.name)}\.(?:new|old)-\d+-\d+")


def _scratch_name(target: Path, kind: str) -> Path:
    return target.with_name(f".{target.name}.{kind}-{os.getpid()}-{time.monotonic_ns()}")


def clean_scratch(target: Path) -> None:
    """Remove the scratch folders left beside ``target`` by writers that died (call it holding
    ``target``'s lock: then no live writer owns one)."""
    target = Path(target)
    pattern = _scratch_pattern(target)
    if not target.parent.is_dir():
        return
    for p in target.parent.iterdir():
        if pattern.fullmatch(p.name):
            if p.is_symlink():  # rmtree refuses links; remove the link, never its target
                p.unlink()
            else:
                shutil.rmtree(p, ignore_errors=True)


_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two existing paths (Linux ``renameat2(RENAME_EXCHANGE)``); False when
    the C library or the filesystem does not support it."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if fn(_AT_FDCWD, os.fsencode(str(a)), _AT_FDCWD, os.fsencode(str(b)), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def replace_dir(new: Path, final: Path) -> None:
    """Put the finished folder ``new`` in place of ``final`` as a whole, then delete the old one.

    With an exchange the switch is one atomic step; without, the old folder is renamed aside
    first (``final`` is briefly absent, never a mix of two runs).
    """
    new, final = Path(new), Path(final)
    if final.is_symlink():  # an exchange would leave the link beside, rmtree would not remove it
        raise _refuse(final, "an output folder")
    if final.exists() and _exchange(new, final):
        shutil.rmtree(new, ignore_errors=True)  # ``new`` now names the previous folder
        return
    if final.exists():
        trash = _scratch_name(final, "old")
        os.replace(final, trash)
        os.replace(new, final)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(new, final)


@contextlib.contextmanager
def atomic_dir(final: Path) -> Iterator[Path]:
    """Lock ``final``, yield an empty scratch folder beside it to fill, and replace ``final`` by
    it as a whole when the block completes; when the block raises, ``final`` is untouched and the
    scratch folder removed.  Raises :class:`FolderBusyError` if another writer holds the lock."""
    final = Path(final)
    with FolderLock(final):
        if final.is_symlink():  # refused before anything is built
            raise _refuse(final, "an output folder")
        clean_scratch(final)
        scratch = _scratch_name(final, "new")
        scratch.mkdir()
        try:
            yield scratch
            replace_dir(scratch, final)
        finally:
            if scratch.exists():
                shutil.rmtree(scratch, ignore_errors=True)
