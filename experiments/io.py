"""Atomic file writes: everything goes to a temporary name beside the target, then is renamed.

An interrupted run never leaves a half-written file: the target is either absent, the previous
version, or complete.  ``atomic_path`` is the one definition; the helpers wrap it.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any, Iterator

import numpy as np

__all__ = ["atomic_path", "atomic_write_text", "atomic_savez"]


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix, hidden) to write; renamed onto ``path`` when
    the block completes, removed when it raises."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path: Path, text: str) -> None:
    """``path.write_text(text)`` (UTF-8), atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_savez(path: Path, **arrays: Any) -> None:
    """``numpy.savez_compressed(path, **arrays)``, atomically."""
    with atomic_path(path) as tmp:
        np.savez_compressed(tmp, **arrays)
