"""Crowd specifications and spawning of start / goal layouts.

Layouts (all non-overlapping: every start, and every goal (except in the corridor, where goals are
only walking directions), at least ``min_separation_m`` apart,
no start within ``clear_radius_m`` of ``robot_start``, no goal within it of ``robot_goal``):

- ``circle_crossing`` (CrowdNav, Chen et al. 2019): people on a circle of radius R about
  ``center``, each position jittered by ``jitter_m`` (uniform ±, CrowdNav's ±0.5 m), goal the
  point opposite through the centre (jittered the same way).  Defaults: R = 4 m, 5 people,
  r = 0.3 m, 1 m/s.
- ``corridor``: two counter-flows along a corridor of ``corridor_length_m`` × ``corridor_width_m``
  centred on ``center`` along x.  Starts uniform in the corridor, half walking +x, half −x, goals
  near the far end (y random).  With ``on_goal = "swap"`` the flows continue.
- ``random_crossing``: starts and goals uniform in ``region``.

``density_ppsm`` (people per m²; classes 0.15 / 0.65 / 1.0) overrides ``count`` by density × area
(area of the region, of the corridor, or of the disc πR² for the circle).
Sampling is random sequential addition with batched vectorised checks; it raises ``ValueError``
when the layout cannot hold the requested people (about 1.4 people/m² at r = 0.3 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

__all__ = [
    "CrowdSpec",
    "spawn_crowd",
    "corridor_walls",
    "CROWD_MODELS",
    "CROWD_LAYOUTS",
    "crowd_count",
]

CROWD_MODELS = ("social_force", "orca", "replay")
CROWD_LAYOUTS = ("circle_crossing", "corridor", "random_crossing")


@dataclass(frozen=True)
class CrowdSpec:
    """A reactive or replayed crowd (scenario ``[crowd]`` table).  World frame, SI units."""

    model: str = "social_force"
    layout: str = "circle_crossing"
    count: int = 5
    density_ppsm: Optional[float] = None
    region: Tuple[float, float, float, float] = (-5.0, -5.0, 5.0, 5.0)
    center: Tuple[float, float] = (0.0, 0.0)
    circle_radius_m: float = 4.0
    jitter_m: float = 0.5
    corridor_width_m: float = 5.6
    corridor_length_m: float = 20.0
    radius_m: float = 0.3
    preferred_speed_mps: float = 1.0
    min_separation_m: Optional[float] = None
    robot_visible: bool = True
    clear_radius_m: float = 1.0
    robot_start: Optional[Tuple[float, float]] = None
    robot_goal: Optional[Tuple[float, float]] = None
    on_goal: str = "stop"
    # Replay (model = "replay"): ``dataset`` is a file stem in the data folder ("zara1", "eth",
    # ...); ``max_pedestrians`` caps the bodies (None: as many as the data has at once).
    dataset: str = "zara1"
    dt_row_s: Optional[float] = None
    time_offset_s: float = 0.0
    crop: Optional[Tuple[float, float, float, float]] = None
    origin_shift: Tuple[float, float] = (0.0, 0.0)
    replace_pedestrian: Optional[int] = None
    max_pedestrians: Optional[int] = None

    def __post_init__(self) -> None:
        if self.model not in CROWD_MODELS:
            raise ValueError(f"crowd.model: {self.model!r}; expected one of {CROWD_MODELS}")
        if self.model != "replay" and self.layout not in CROWD_LAYOUTS:
            raise ValueError(f"crowd.layout: {self.layout!r}; expected one of {CROWD_LAYOUTS}")
        if self.on_goal not in ("stop", "new_goal", "swap"):
            raise ValueError(f"crowd.on_goal: {self.on_goal!r}; expected stop, new_goal or swap")
        if self.count < 0:
            raise ValueError(f"crowd.count must be >= 0, got {self.count}")
        if self.density_ppsm is not None and not self.density_ppsm >= 0:
            raise ValueError(f"crowd.density_ppsm must be >= 0, got {self.density_ppsm}")
        if not self.radius_m > 0:
            raise ValueError(f"crowd.radius_m must be > 0, got {self.radius_m}")
        xmin, ymin, xmax, ymax = self.region
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"crowd.region must be (xmin, ymin, xmax, ymax), got {self.region}")

    @property
    def separation_m(self) -> float:
        """Minimum centre distance between spawned people (default 2r + 0.1 m)."""
        if self.min_separation_m is not None:
            return float(self.min_separation_m)
        return 2.0 * self.radius_m + 0.1

    def layout_area_m2(self) -> float:
        if self.layout == "circle_crossing":
            return math.pi * self.circle_radius_m**2
        if self.layout == "corridor":
            return self.corridor_width_m * self.corridor_length_m
        xmin, ymin, xmax, ymax = self.region
        return (xmax - xmin) * (ymax - ymin)

    def goal_region(self) -> Tuple[float, float, float, float]:
        """Where ``on_goal = "new_goal"`` draws new goals."""
        cx, cy = self.center
        if self.layout == "circle_crossing":
            r = self.circle_radius_m
            return (cx - r, cy - r, cx + r, cy + r)
        if self.layout == "corridor":
            hl = 0.5 * self.corridor_length_m
            hw = 0.5 * self.corridor_width_m - self.radius_m
            return (cx - hl, cy - hw, cx + hl, cy + hw)
        x0, y0, x1, y1 = self.region
        return (x0, y0, x1, y1)


def crowd_count(spec: CrowdSpec) -> int:
    """Number of people: ``round(density × area)`` if a density is given, else ``count``."""
    if spec.density_ppsm is not None:
        return int(round(spec.density_ppsm * spec.layout_area_m2()))
    return int(spec.count)


def corridor_walls(spec: CrowdSpec) -> np.ndarray:
    """The two side walls (2, 2, 2) of a ``corridor`` layout (none for other layouts).

    The world adds them to the static map so that pedestrians and LIDAR see the corridor.
    """
    if spec.layout != "corridor":
        return np.zeros((0, 2, 2))
    cx, cy = spec.center
    hl, hw = 0.5 * spec.corridor_length_m, 0.5 * spec.corridor_width_m
    return np.array(
        [
            [[cx - hl, cy - hw], [cx + hl, cy - hw]],
            [[cx - hl, cy + hw], [cx + hl, cy + hw]],
        ]
    )


def _far_enough(cands: np.ndarray, placed: np.ndarray, sep: float) -> np.ndarray:
    if placed.shape[0] == 0:
        return np.ones(cands.shape[0], dtype=bool)
    d = np.linalg.norm(cands[:, None, :] - placed[None, :, :], axis=-1)
    return np.all(d >= sep, axis=1)


def _sample_pairs(
    sampler, count: int, spec: CrowdSpec, rng: np.random.Generator, separate_goals: bool = True
):
    """Random sequential addition of (start, goal) pairs from ``sampler(rng, m) -> (s, g)``."""
    sep = spec.separation_m
    starts = np.zeros((0, 2))
    goals = np.zeros((0, 2))
    robot_s = None if spec.robot_start is None else np.asarray(spec.robot_start, float)
    robot_g = None if spec.robot_goal is None else np.asarray(spec.robot_goal, float)
    clear = spec.clear_radius_m + spec.radius_m
    batch = 64
    tries = 0
    max_tries = 2000 * max(count, 1)
    while starts.shape[0] < count:
        if tries > max_tries:
            raise ValueError(
                f"spawn_crowd: could only place {starts.shape[0]} of {count} people "
                f"({spec.layout}, separation {sep:.2f} m); lower the count or density"
            )
        s, g = sampler(rng, batch)
        tries += batch
        ok = np.ones(batch, dtype=bool)
        if robot_s is not None:
            ok &= np.linalg.norm(s - robot_s, axis=1) >= clear
        if robot_g is not None:
            ok &= np.linalg.norm(g - robot_g, axis=1) >= clear
        ok &= _far_enough(s, starts, sep)
        if separate_goals:
            ok &= _far_enough(g, goals, sep)
        for i in np.flatnonzero(ok):
            if starts.shape[0] >= count:
                break
            # Candidates of the same batch must also be apart from each other.
            if starts.shape[0] and (
                np.min(np.linalg.norm(starts - s[i], axis=1)) < sep
                or (separate_goals and np.min(np.linalg.norm(goals - g[i], axis=1)) < sep)
            ):
                continue
            starts = np.vstack([starts, s[i]])
            goals = np.vstack([goals, g[i]])
    return starts, goals


def spawn_crowd(spec: CrowdSpec, rng: np.random.Generator) -> Tuple[np.ndarray, np.ndarray]:
    """Starts (P, 2) and goals (P, 2) for ``spec.layout`` (see the module docstring)."""
    count = crowd_count(spec)
    cx, cy = spec.center
    c = np.array([cx, cy], dtype=float)
    j = spec.jitter_m

    if spec.layout == "circle_crossing":
        r = spec.circle_radius_m

        def sampler(g, m):
            ang = g.uniform(0.0, 2.0 * np.pi, m)
            u = np.column_stack([np.cos(ang), np.sin(ang)])
            s = c + r * u + g.uniform(-j, j, (m, 2))
            goal = c - r * u + g.uniform(-j, j, (m, 2))
            return s, goal

    elif spec.layout == "corridor":
        hl = 0.5 * spec.corridor_length_m
        hw = 0.5 * spec.corridor_width_m - spec.radius_m
        if hw <= 0:
            raise ValueError("crowd.corridor_width_m must exceed the pedestrian diameter")
        end = max(hl - spec.radius_m - 0.2, 0.0)

        def sampler(g, m):
            direction = np.where(g.random(m) < 0.5, 1.0, -1.0)
            s = np.column_stack([g.uniform(-end, end, m), g.uniform(-hw, hw, m)]) + c
            goal = np.column_stack([direction * end, g.uniform(-hw, hw, m)]) + c
            # A start already at its own end walks to the other one.
            flip = direction * (s[:, 0] - cx) > end - 1.0
            goal[flip, 0] = cx - direction[flip] * end
            return s, goal

    else:  # random_crossing
        xmin, ymin, xmax, ymax = spec.region
        lo = np.array([xmin, ymin]) + spec.radius_m
        hi = np.array([xmax, ymax]) - spec.radius_m

        def sampler(g, m):
            return g.uniform(lo, hi, (m, 2)), g.uniform(lo, hi, (m, 2))

    return _sample_pairs(sampler, count, spec, rng, separate_goals=spec.layout != "corridor")
