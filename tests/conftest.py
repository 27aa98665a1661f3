"""Shared test set-up: headless EGL rendering, the hypothesis profiles, and `slow` tests kept out
of the default suite."""

import os

import pytest
from hypothesis import settings

os.environ.setdefault("MUJOCO_GL", "egl")

# CI (CI=true) replays the same examples on every run, so a red build is reproducible and a green
# one is not luck; locally the examples are random, which keeps finding new cases.  Override with
# HYPOTHESIS_PROFILE=ci|dev.
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


def pytest_collection_modifyitems(config, items):
    """Tests marked ``slow`` run only when asked for (``-m slow`` or QOLO_SLOW=1)."""
    if "slow" in (config.getoption("markexpr") or "") or os.environ.get("QOLO_SLOW"):
        return
    skip = pytest.mark.skip(reason="slow: run with -m slow (or QOLO_SLOW=1)")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
