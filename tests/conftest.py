"""Shared test set-up: headless EGL rendering and the shared/ data folder."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def shared_dir():
    from experiments.config import shared_dir as find

    d = find()
    if d is None:
        pytest.skip("shared/ data folder not found (set QOLO_SHARED_DIR)")
    return d
