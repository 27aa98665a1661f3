"""Shared test set-up: headless EGL rendering and the hypothesis profiles."""

import os

from hypothesis import settings

os.environ.setdefault("MUJOCO_GL", "egl")

# CI (CI=true) replays the same examples on every run, so a red build is reproducible and a green
# one is not luck; locally the examples are random, which keeps finding new cases.  Override with
# HYPOTHESIS_PROFILE=ci|dev.
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))
