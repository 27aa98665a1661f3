"""Locating ``shared/data/ds_reference`` for the planning tests (env var QOLO_SHARED_DIR or
``<repo>/../shared``)."""

from __future__ import annotations

import os
from pathlib import Path


def shared_dir() -> Path:
    env = os.environ.get("QOLO_SHARED_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared"


def ds_reference_dir() -> Path:
    return shared_dir() / "data" / "ds_reference"
