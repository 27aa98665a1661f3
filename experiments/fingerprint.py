"""The fingerprint of what computes a result: source tree, numerics libraries, configuration.

A sweep cell (and so every run of ``qolo regress``) records the fingerprint it was computed
with; a finished cell is reused only while the fingerprint is the same.  Three parts:

* :func:`source_digest`: SHA-256 over the *contents* (never mtimes) of every file of the
  packages that determine results (``pipeline/``, ``sim/``, ``experiments/``, ``crowd_models/``,
  ``assets/``) beside the imported ``experiments`` package, plus any interpreter start-up hook
  (``sitecustomize`` / ``usercustomize``) loaded into this process, since a hook can patch any
  of them.  Baselines (``*.baseline.json``) are outputs, not inputs, and are left out, so
  ``qolo regress --update`` does not invalidate its own runs.  Computed once per process.
* :func:`library_versions`: the installed versions (``importlib.metadata``) of the locked
  numerics packages and of Python, and the environment variables that select a computation
  path (``QOLO_KERNELS``).
* the resolved configuration of the cell (its effective scenario document or function params),
  given by the caller.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import sys
from pathlib import Path
from typing import Dict, Tuple

__all__ = ["NUMERICS_PACKAGES", "SOURCE_DIRS", "fingerprint", "library_versions", "source_digest"]

ROOT = Path(__file__).resolve().parents[1]
#: The folders whose files determine a result.
SOURCE_DIRS: Tuple[str, ...] = ("pipeline", "sim", "experiments", "crowd_models", "assets")
#: The locked packages whose numerics reach a result (solvers, physics, linear algebra).
NUMERICS_PACKAGES: Tuple[str, ...] = ("mujoco", "casadi", "numpy", "scipy", "scikit-learn", "osqp",
                                      "dm-control", "numba", "llvmlite")
#: Environment variables that select a computation path (the crowd kernels: compiled or numpy,
#: equal to round-off, not bit for bit).
PATH_VARIABLES: Tuple[str, ...] = ("QOLO_KERNELS",)
_STARTUP_HOOKS = ("sitecustomize", "usercustomize")


def _skipped(rel: Path) -> bool:
    return (any(part == "__pycache__" or part.startswith(".") for part in rel.parts)
            or rel.suffix in (".pyc", ".pyo") or rel.name.endswith(".baseline.json"))


def _hash_file(h: hashlib._Hash, label: str, path: Path) -> None:
    h.update(label.encode("utf-8", "surrogateescape") + b"\0")
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    h.update(b"\0")


@functools.cache
def source_digest(root: Path = ROOT) -> str:
    """SHA-256 of the result-determining source files under ``root`` and the start-up hooks."""
    h = hashlib.sha256()
    for top in SOURCE_DIRS:
        base = root / top
        if not base.is_dir():
            continue
        files = sorted(p for p in base.rglob("*") if p.is_file() and not _skipped(p.relative_to(root)))
        for p in files:
            _hash_file(h, p.relative_to(root).as_posix(), p)
    for name in _STARTUP_HOOKS:
        mod = sys.modules.get(name)
        path = getattr(mod, "__file__", None)
        if path and Path(path).is_file():
            _hash_file(h, f"<{name}>", Path(path))
    return h.hexdigest()


@functools.cache
def _versions() -> Tuple[Tuple[str, str], ...]:
    from importlib import metadata

    out = [("python", platform.python_version())]
    for pkg in NUMERICS_PACKAGES:
        try:
            out.append((pkg, metadata.version(pkg)))
        except metadata.PackageNotFoundError:
            pass
    return tuple(out)


def library_versions() -> Dict[str, str]:
    """``{"python": ..., package: version}`` for the installed numerics packages."""
    return dict(_versions())


def fingerprint(config_json: str) -> str:
    """The fingerprint of a result computed from ``config_json`` (canonical JSON of the
    resolved configuration) by this process's code and libraries."""
    h = hashlib.sha256()
    h.update(source_digest().encode())
    for k, v in _versions():
        h.update(f"\0{k}={v}".encode())
    for var in PATH_VARIABLES:  # read now: the environment is the caller's, not cached
        h.update(f"\0${var}={os.environ.get(var, '')}".encode("utf-8", "surrogateescape"))
    h.update(b"\0config\0" + config_json.encode("utf-8", "surrogateescape"))
    return h.hexdigest()
