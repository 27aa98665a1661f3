"""Regression: the reference-compatible mode reproduces tests/data/ds_reference (all 4 variants)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.planning import reference_compat
from tests.unit._planning_data import ds_reference_dir

FILES = ("single_ellipse.json", "three_ellipses.json")
VARIANTS = (
    "EllipseWithAxes__tail_effect_true",
    "EllipseWithAxes__tail_effect_false",
    "LegacyEllipse__tail_effect_true",
    "LegacyEllipse__tail_effect_false",
)


def _load(name):
    path = ds_reference_dir() / name
    return json.loads(path.read_text())


def _max_error(data, variant_name):
    var = next(v for v in data["variants"] if v["name"] == variant_name)
    gamma = "euclidean" if variant_name.startswith("EllipseWithAxes") else "proportional"
    tail = variant_name.endswith("_true")
    recs = [
        r for r in var["records"]
        if not r["inside"] and np.hypot(*r["f"]) > 0 and all(g != 0 for g in r["gamma"])
    ]
    assert len(recs) > 300
    v = np.array([reference_compat.velocity(r["x"], r["f"], data["obstacles"], gamma, tail) for r in recs])
    ref = np.array([r["v"] for r in recs])
    return float(np.max(np.abs(v - ref)))


@pytest.mark.parametrize("fname", FILES)
@pytest.mark.parametrize("variant", VARIANTS)
def test_reference_compat_matches_library_field_to_1e_8(fname, variant):
    err = _max_error(_load(fname), variant)
    assert err <= 1e-8, f"{fname} {variant}: max error {err:.3e}"


def test_vectorised_compat_field_equals_pointwise_velocity():
    data = _load("three_ellipses.json")
    var = data["variants"][0]
    obs = data["obstacles"]
    pts = np.array([r["x"] for r in var["records"]])
    f = np.array([r["f"] for r in var["records"]])
    field = reference_compat.compat_field(
        pts, f, [o["center"] for o in obs], [o["semi_axes"] for o in obs],
        [o["orientation"] for o in obs], gamma="euclidean", tail_effect=True,
    )
    for k in range(0, len(pts), 37):
        np.testing.assert_allclose(field[k], reference_compat.velocity(pts[k], f[k], obs, "euclidean", True))


def test_moving_rotating_ellipse_uses_library_velocity_term():
    ell = [{"center": [0.0, 0.0], "semi_axes": [1.0, 0.5], "orientation": 0.0,
            "linear_velocity": [-0.5, 0.0], "angular_velocity": 0.4}]
    x = np.array([2.0, 0.0])
    f = np.array([-1.0, 0.0])
    v = reference_compat.velocity(x, f, ell, "euclidean", False)
    # by hand: n = (1, 0), v_lin·n < 0 → no linear part; angular part ω × x = (0, 0.8),
    # Γ = 2 → decay e^-1, weight 1
    xd = np.exp(-1.0) * np.array([0.0, 0.8])
    vr = f - xd
    lam_r, lam_e = 0.5, 1.5
    expected = np.array([lam_r * vr[0], lam_e * vr[1]]) + xd
    np.testing.assert_allclose(v, expected, atol=1e-12)
    ell[0]["linear_velocity"] = [-0.5, 0.0]
    ell[0]["center"] = [3.0, 0.0]  # now the obstacle moves towards x: linear part 1.3 (v·n) n
    v2 = reference_compat.velocity(x, f, ell, "euclidean", False)
    assert np.all(np.isfinite(v2)) and v2[0] < v[0]


def test_special_cases_of_the_library():
    ell = [{"center": [0.0, 0.0], "semi_axes": [1.0, 1.0], "orientation": 0.0}]
    np.testing.assert_array_equal(reference_compat.velocity([0.0, 0.0], [1.0, 0.0], ell), [0.0, 0.0])
    np.testing.assert_array_equal(reference_compat.velocity([2e6, 0.0], [1.0, 2.0], ell), [1.0, 2.0])
    assert np.all(reference_compat.velocity([3.0, 0.0], [0.0, 0.0], ell) == 0.0)
