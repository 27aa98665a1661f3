"""Atomic file writes: everything goes to a temporary name beside the target, then is renamed.

An interrupted run never leaves a half-written file: the target is either absent, the previous
version, or complete.  ``atomic_path`` is the one definition; the helpers wrap it.

JSON is written strict (RFC 8259, what every reader accepts): ``dumps_json`` maps every non-finite
number (NaN, ±inf, numpy's too) to ``null`` and refuses anything else JSON cannot hold
(``allow_nan=False``), so ``metrics.json`` and every other JSON file of a run reads back with
strict parsers; ``null`` means "not measured / not finite" as it does in the metrics.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

import numpy as np

__all__ = ["atomic_path", "atomic_write_text", "atomic_savez", "atomic_write_json", "dumps_json",
           "strict_json"]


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
