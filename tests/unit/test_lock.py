"""The environment the tests run in is the committed lock: every locked package at its locked version."""

import re
import sys
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LOCK = ROOT / "requirements.lock"
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)\s*(?:;\s*(.+?))?\s*\\?$")


def _locked_for_this_interpreter():
    from packaging.markers import Marker

    pins = {}
    for line in LOCK.read_text().splitlines():
        m = _PIN.match(line)
        if m and (m.group(3) is None or Marker(m.group(3)).evaluate()):
            pins[m.group(1).lower().replace("_", "-")] = m.group(2)
    return pins


def test_lock_pins_the_numerics_sensitive_packages():
    pins = _locked_for_this_interpreter()
    for name in ("mujoco", "casadi", "numpy", "scipy", "scikit-learn", "dm-control", "osqp"):
        assert name in pins, name


@pytest.mark.skipif(sys.prefix == sys.base_prefix, reason="not in a virtual environment")
def test_installed_versions_equal_the_lock():
    if Path(sys.prefix).name != ".venv":
        pytest.skip(f"{sys.prefix} is not the locked .venv (make test-latest, or a user's own env)")
    wrong = {}
    for name, version in _locked_for_this_interpreter().items():
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            have = None
        if have != version:
            wrong[name] = (version, have)
    assert not wrong, f"installed ≠ requirements.lock (run `make install`): {wrong}"
