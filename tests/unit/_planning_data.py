"""Where the planning tests find the DS reference fields (``tests/data/ds_reference``)."""

from __future__ import annotations

from pathlib import Path


def ds_reference_dir() -> Path:
    return Path(__file__).resolve().parents[1] / "data" / "ds_reference"
