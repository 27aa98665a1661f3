"""Shared test set-up: headless EGL rendering."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

