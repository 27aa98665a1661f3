"""Compiled (numba) kernels of the crowd models' per-step work: social force and ORCA.

Each kernel is a scalar-loop transcription of the numpy reference path
(:mod:`sim.crowd.social_force` with :mod:`crowd_models.social_force`, and
:func:`crowd_models.orca.orca_velocities` with its linear programs), operation for operation and
in the same summation order (``np.bincount`` adds pairs in row-major order onto zero, then each
group's sum is added in turn), so that results are bit-identical wherever the elementary
functions agree (``exp``, ``hypot`` may differ from numpy's by an ulp).  Ties in ORCA's
nearest-neighbour order are broken by index here (numpy's argsort leaves them unspecified).

Compilation is cached on disk (``cache=True``): in ``NUMBA_CACHE_DIR`` if set, else
``~/.cache/qolo/numba`` (``XDG_CACHE_HOME`` honoured), else a per-user folder in the temporary
directory when the home is not writable (a read-only install still runs).  Which path runs is
chosen by ``QOLO_KERNELS`` (:func:`sim.crowd.goal_seeking.use_compiled_kernels`); this module is
imported only when the compiled path is chosen, so loading a configuration imports no numba.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _writable_cache_dir() -> str:
    """First writable of the per-user cache folders (created if missing)."""
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    for cand in (
        Path(xdg) / "qolo" / "numba",
        Path(tempfile.gettempdir()) / f"qolo-numba-{uid}",
    ):
        try:
            cand.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(cand, os.W_OK | os.X_OK):
            return str(cand)
    return ""


# numba reads NUMBA_CACHE_DIR once, when it is first imported: set the default before that.
if not os.environ.get("NUMBA_CACHE_DIR"):
    _dir = _writable_cache_dir()
    if _dir:
        os.environ["NUMBA_CACHE_DIR"] = _dir

import numpy as np  # noqa: E402

from sim.crowd.kernels.orca import orca_step_velocities  # noqa: E402
from sim.crowd.kernels.social_force import social_force_substeps  # noqa: E402

__all__ = ["social_force_substeps", "orca_step_velocities", "warm_up"]


def warm_up() -> None:
    """Compile (or load from the disk cache) every kernel, on a tiny scene."""
    pos = np.array([[0.0, 0.0], [1.0, 0.2]])
    vel = np.zeros((2, 2))
    goal = np.array([[5.0, 0.0], [-5.0, 0.0]])
    radii = np.full(2, 0.3)
    none2 = np.zeros((0, 2))
    walls = np.array([[[-5.0, 2.0], [5.0, 2.0]]])
    circles = np.array([[0.0, -2.0, 0.5]])
    seg = np.array([[3.0, 0.0], [2.5, 0.0]])
    prm = (
        0.5,
        7.0,
        0.3,
        7.0,
        0.4,
        50.0,
        0.2,
        1500.0,
        3000.0,
        -0.17,
        0.5,
        0.7,
        0.1,
        3.0,
        4.0,
        3.0,
        1.57,
    )
    social_force_substeps(
        pos,
        vel,
        goal,
        np.ones(2),
        np.zeros(2, np.bool_),
        radii,
        np.zeros(2, np.int64),
        np.full(1, 2.0),
        none2,
        none2,
        np.zeros(0),
        walls,
        circles,
        True,
        seg,
        0.4,
        np.zeros(2),
        prm,
        True,
        True,
        3,
        2,
        0.025,
        np.full(2, 1.3),
    )
    orca_step_velocities(
        pos,
        vel,
        radii,
        goal * 0.1,
        np.ones(2),
        pos,
        vel,
        radii + 0.01,
        np.full(2, 0.5),
        2,
        circles,
        walls,
        0.01,
        10.0,
        10,
        0.2,
        0.2,
        5.0,
        10.0,
    )
