"""The thesis §6.2.1 gain search (Eq. 6.20–6.21 smoothness and distance costs, Fig. 6.16) as a
sweep ``function`` cell: stabilized-feedback gains on the Test 4 scenario (ideal unicycle + the
modulated DS of three ellipses, 5 % input and Gaussian state noise, 25 s).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Callable, Dict, Sequence

import numpy as np

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- thesis gain grid
@dataclass(frozen=True)
class GainGridParams:
    """One cell of the §6.2.1 gain grid search (Test 4 scenario; see :func:`gain_grid_cell`).

    ``ds``: "modulated" (the three ellipses of Test 4, as in the thesis) or "linear" (obstacle-
    free).  ``noise``: the thesis's 5 % input noise and N(0, (0.03, 0.03, 0.04)) state noise.
    """

    k1: float = 1.5
    k2: float = 1.8
    k3: float = 2.5
    ds: str = "modulated"
    noise: bool = True
    duration_s: float = 25.0
    lookahead_s: float = 0.05

    def __post_init__(self) -> None:
        if self.ds not in ("modulated", "linear"):
            raise ValueError("ds: must be 'modulated' or 'linear'")
        if self.duration_s <= 0:
            raise ValueError("duration_s: must be > 0")


#: Test 4 ellipses (centre, semi-axes), thesis §6.2.1 (= experiments/scenarios/thesis_ch6_static_ellipses).
TEST4_ELLIPSES = (((3.5, 0.1), (0.3, 0.4)), ((7.0, -1.0), (0.3, 0.7)), ((2.0, 0.0), (0.7, 0.3)))


def _modulated_test4_ds(goal, max_speed: float) -> Callable[[np.ndarray], np.ndarray]:
    from pipeline.planning.config import ModulationConfig
    from pipeline.planning.modulation import linear_ds, modulated_velocity, saturate

    centers = np.array([c for c, _ in TEST4_ELLIPSES], float)
    axes = np.array([a for _, a in TEST4_ELLIPSES], float)
    angles = np.zeros(len(centers))
    cfg = ModulationConfig(max_speed_mps=max_speed)
    goal = np.asarray(goal, float)

    def ds(p: np.ndarray) -> np.ndarray:
        f = saturate(linear_ds(p, goal), max_speed)
        return np.asarray(modulated_velocity(p, f, centers, axes, angles, config=cfg,
                                             attractor=goal).velocity, float)

    return ds


def gain_grid_cell(params: GainGridParams, seed: int) -> Dict[str, Any]:
    """One stabilized-feedback cell of the thesis's 8³ grid search (§6.2.1 Test 4, Fig. 6.16).

    Calls :func:`pipeline.control.stabilized_feedback.grid_search` on the one-cell subset
    (k1, k2, k3) with the Test 4 scenario (start [0, −0.5, 0], goal [10, 0], 25 s, dt 0.05, the
    modulated DS of the three ellipses, noise seeded by ``seed``).  Returns ``k1..k3``, the grid
    ``index`` (i1·64 + i2·8 + i3 when the gains are thesis grid values, else −1),
    ``distance_cost``, ``derivative_cost`` (Eq. 6.20–6.21) and ``final_distance_m``.
    """
    from pipeline.control.stabilized_feedback import (
        GRID_VALUES,
        GridScenario,
        grid_search,
    )

    sc = GridScenario(duration_s=params.duration_s, lookahead_s=params.lookahead_s,
                      input_noise_fraction=0.05 if params.noise else 0.0,
                      state_noise_sigma=(0.03, 0.03, 0.04) if params.noise else None, seed=int(seed))
    ds = _modulated_test4_ds(sc.goal, sc.max_speed_mps) if params.ds == "modulated" else None
    row = grid_search(cells=[(params.k1, params.k2, params.k3)], scenario=sc, ds=ds)[0]
    idx = [_grid_index(k, GRID_VALUES) for k in (params.k1, params.k2, params.k3)]
    m = len(GRID_VALUES)
    row["index"] = idx[0] * m * m + idx[1] * m + idx[2] if min(idx) >= 0 else -1
    return {k: (float(v) if k != "index" else int(v)) for k, v in row.items()}


gain_grid_cell.params_type = GainGridParams  # type: ignore[attr-defined]
gain_grid_cell.metric_names = ("index", "k1", "k2", "k3", "distance_cost",  # type: ignore[attr-defined]
                               "derivative_cost", "final_distance_m")


def _grid_index(v: float, values: Sequence[float]) -> int:
    for i, g in enumerate(values):
        if abs(g - v) <= 1e-9 * max(1.0, abs(g)):
            return i
    return -1
