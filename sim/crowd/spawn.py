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
With ``group_size`` k > 1 (social force only) the layout places groups instead of people:
``ceil(count / k)`` groups (the last one may be smaller), each a line abreast of its members,
``separation_m`` apart across the group's walking direction (the formation Moussaïd et al. 2010
observed at low density), the whole group sharing one start and one goal (every member walks
to the group's goal at its own offset in the line).  Groups are placed as discs of radius
(k − 1)/2 × separation_m (so members of different groups stay ``separation_m`` apart);
:func:`group_ids` numbers them: person i is in group i // k.
Sampling is random sequential addition (RSA) with batched vectorised checks.  A crowd is refused
when it is built (``CrowdSpec``, ``ValueError`` naming ``count`` or ``density_ppsm``) if it asks for
more than :func:`crowd_capacity`: RSA of discs of diameter ``separation_m`` jams at 54.7 % of the
area they can be placed in (Feder 1980; about 1.4 people/m² at r = 0.3 m), and never more than
:data:`MAX_CROWD_PEOPLE`.  Below that bound sampling stops after :data:`MAX_SPAWN_CANDIDATES`
candidates and raises :class:`SpawnError` (seconds, not minutes) when it could not place everyone
(an unlucky draw near the bound, or ``clear_radius_m`` zones that take the room).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Tuple

import numpy as np

from pipeline.types import WORLD_RANGE
from sim.constants import SAFE_NAME, SAFE_NAME_RULE

__all__ = [
    "CrowdSpec",
    "SpawnError",
    "crowd_capacity",
    "MAX_CROWD_PEOPLE",
    "spawn_crowd",
    "corridor_walls",
    "CROWD_MODELS",
    "CROWD_LAYOUTS",
    "crowd_count",
    "group_ids",
    "MAX_GROUP_SIZE",
]

CROWD_MODELS = ("social_force", "orca", "replay")
#: At most this many people in a crowd (spawned or replayed): each is a MuJoCo body, a LIDAR
#: target and a row of every crowd model's pairwise terms.
MAX_CROWD_PEOPLE = 1000
#: Random sequential addition of equal discs jams at this share of the area (Feder 1980).
RSA_JAMMING_COVERAGE = 0.547
#: The spawner draws at most this many candidate positions before giving up (a bounded time).
MAX_SPAWN_CANDIDATES = 200_000


class SpawnError(ValueError):
    """The crowd could not be placed; ``key`` is the dotted scenario key to change."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key = key


CROWD_LAYOUTS = ("circle_crossing", "corridor", "random_crossing")
#: Largest group: a line abreast of more people is no longer a walking group.
MAX_GROUP_SIZE = 8


@dataclass(frozen=True)
class CrowdSpec:
    """A reactive or replayed crowd (scenario ``[crowd]`` table).  World frame, SI units."""

    model: str = field(
        default="social_force",
        metadata={
            "doc": "crowd motion: social_force, orca (both react to the robot when robot_visible) or replay (recorded trajectories of dataset)",
            "choices": CROWD_MODELS,
        },
    )
    layout: str = field(
        default="circle_crossing",
        metadata={
            "used_when": ("model", ("social_force", "orca")),
            "doc": "start/goal layout: circle_crossing, corridor or random_crossing",
            "choices": CROWD_LAYOUTS,
        },
    )
    count: int = field(
        default=5,
        metadata={
            "used_when": ("model", ("social_force", "orca")),
            "doc": "number of people (replaced by density_ppsm when set)",
            "range": f"[0, {MAX_CROWD_PEOPLE}]",
        },
    )
    density_ppsm: Optional[float] = field(
        default=None,
        metadata={
            "used_when": ("model", ("social_force", "orca")),
            "doc": "people per m² of the layout's area (circle: πR², corridor, region); replaces count (none: use count)",
            "range": "[0, 10]",
        },
    )
    region: Tuple[float, float, float, float] = field(
        default=(-5.0, -5.0, 5.0, 5.0),
        metadata={
            "used_when": (("model", ("social_force", "orca")), ("layout", ("random_crossing",))),
            "doc": "starts and goals uniform in xmin, ymin, xmax, ymax (m)",
            "range": WORLD_RANGE,
        },
    )
    center: Tuple[float, float] = field(
        default=(0.0, 0.0),
        metadata={
            "used_when": (
                ("model", ("social_force", "orca")),
                ("layout", ("circle_crossing", "corridor")),
            ),
            "doc": "centre x, y of the circle or the corridor (m)",
            "range": WORLD_RANGE,
        },
    )
    circle_radius_m: float = field(
        default=4.0,
        metadata={
            "used_when": (("model", ("social_force", "orca")), ("layout", ("circle_crossing",))),
            "doc": "radius R of the circle the people start on (m)",
            "range": "[0.1, 1000]",
        },
    )
    jitter_m: float = field(
        default=0.5,
        metadata={
            "used_when": (("model", ("social_force", "orca")), ("layout", ("circle_crossing",))),
            "doc": "uniform ± jitter of each start and goal position (m)",
            "range": "[0, 100]",
        },
    )
    corridor_width_m: float = field(
        default=5.6,
        metadata={
            "used_when": (("model", ("social_force", "orca")), ("layout", ("corridor",))),
            "doc": "width across the corridor (y) (m)",
            "range": "[0.1, 1000]",
        },
    )
    corridor_length_m: float = field(
        default=20.0,
        metadata={
            "used_when": (("model", ("social_force", "orca")), ("layout", ("corridor",))),
            "doc": "length along the corridor (x) (m)",
            "range": "[1, 10000]",
        },
    )
    radius_m: float = field(
        default=0.3,
        metadata={
            "used_when": ("model", ("social_force", "orca", "replay")),
            "doc": "body radius of every person (m)",
            "range": "[0.05, 2]",
        },
    )
    preferred_speed_mps: float = field(
        default=1.0,
        metadata={
            "used_when": ("model", ("social_force", "orca")),
            "doc": "walking speed each person seeks (m/s)",
            "range": "[0.01, 10]",
        },
    )
    min_separation_m: Optional[float] = field(
        default=None,
        metadata={
            "used_when": ("model", ("social_force", "orca")),
            "doc": "minimum distance between spawned starts (and goals) (m; none: 2 × radius_m + 0.1 m)",
            "range": "[0, 100]",
        },
    )
    robot_visible: bool = field(
        default=True,
        metadata={
            "used_when": ("model", ("social_force", "orca")),
            "doc": "the people see and avoid the robot (false: they walk through its place)",
        },
    )
    clear_radius_m: float = field(
        default=1.0,
        metadata={
            "used_when": ("model", ("social_force", "orca")),
            "doc": "no start within this of robot_start and no goal within it of robot_goal (m)",
            "range": "[0, 1000]",
        },
    )
    robot_start: Optional[Tuple[float, float]] = field(
        default=None,
        metadata={
            "used_when": ("model", ("social_force", "orca")),
            "doc": "point kept clear of starts (x, y; none: no clearing)",
            "range": WORLD_RANGE,
        },
    )
    robot_goal: Optional[Tuple[float, float]] = field(
        default=None,
        metadata={
            "used_when": ("model", ("social_force", "orca")),
            "doc": "point kept clear of goals (x, y; none: no clearing)",
            "range": WORLD_RANGE,
        },
    )
    on_goal: str = field(
        default="stop",
        metadata={
            "used_when": ("model", ("social_force", "orca")),
            "doc": "at its goal a person stops, gets a new random goal (new_goal), or swaps start and goal (swap)",
            "choices": ("stop", "new_goal", "swap"),
        },
    )
    group_size: int = field(
        default=1,
        metadata={
            "used_when": ("model", ("social_force",)),
            "doc": "people per group: spawned side by side with a shared goal, held together by the group forces of Moussaïd et al. 2010 (1: no groups)",
            "range": f"[1, {MAX_GROUP_SIZE}]",
        },
    )
    group_gaze_ps: float = field(
        default=4.0,
        metadata={
            "used_when": ("model", ("social_force",)),
            "doc": "gaze gain β1: deceleration −β1 α v of a member whose head must turn by α (rad) beyond the vision field to see the group's centre (1/s; Moussaïd et al. 2010)",
            "range": "[0, 100]",
        },
    )
    group_attraction_mps2: float = field(
        default=3.0,
        metadata={
            "used_when": ("model", ("social_force",)),
            "doc": "attraction β2 toward the group's centre of mass, acting beyond (k − 1)/2 m from it (m/s²; Moussaïd et al. 2010)",
            "range": "[0, 100]",
        },
    )
    group_vision_half_angle_deg: float = field(
        default=90.0,
        metadata={
            "used_when": ("model", ("social_force",)),
            "doc": "half-angle φ of the vision field around the walking direction in the gaze term (deg; Moussaïd et al. 2010)",
            "range": "[0, 180]",
        },
    )
    dataset: str = field(
        default="zara1",
        metadata={
            "used_when": ("model", ("replay",)),
            "doc": "trajectory file stem in sim/crowd/data: eth, hotel, univ, univ_students001, zara1, zara2",
            "pattern": SAFE_NAME,
            "pattern_doc": SAFE_NAME_RULE,
        },
    )
    dt_row_s: Optional[float] = field(
        default=None,
        metadata={
            "used_when": ("model", ("replay",)),
            "doc": "time between the file's frames (s; none: the dataset's known period)",
            "range": "(0, 100]",
        },
    )
    time_offset_s: float = field(
        default=0.0,
        metadata={
            "used_when": ("model", ("replay",)),
            "doc": "simulation time t plays data time t + this (s)",
            "range": "[0, 1e6]",
        },
    )
    crop: Optional[Tuple[float, float, float, float]] = field(
        default=None,
        metadata={
            "used_when": ("model", ("replay",)),
            "doc": "only people inside xmin, ymin, xmax, ymax of the data are replayed, while inside (data frame, m; none: all)",
            "range": WORLD_RANGE,
        },
    )
    origin_shift: Tuple[float, float] = field(
        default=(0.0, 0.0),
        metadata={
            "used_when": ("model", ("replay",)),
            "doc": "added to every replayed position (m)",
            "range": WORLD_RANGE,
        },
    )
    replace_pedestrian: Optional[int] = field(
        default=None,
        metadata={
            "used_when": ("model", ("replay",)),
            "doc": "this person id is not replayed (its path can serve as the target's; none: all replayed)",
            "range": "[0, 1e9]",
        },
    )
    max_pedestrians: Optional[int] = field(
        default=None,
        metadata={
            "used_when": ("model", ("replay",)),
            "doc": "at most this many bodies at once; tracks that do not fit are dropped (none: as many as the data has)",
            "range": f"[0, {MAX_CROWD_PEOPLE}]",
        },
    )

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
        if not 1 <= self.group_size <= MAX_GROUP_SIZE:
            raise ValueError(
                f"crowd.group_size must be in [1, {MAX_GROUP_SIZE}], got {self.group_size}"
            )
        if self.group_size > 1 and self.model != "social_force":
            raise ValueError(
                f"crowd.group_size: groups need model = social_force, got {self.model!r}"
            )
        for name, hi in (
            ("group_gaze_ps", 100.0),
            ("group_attraction_mps2", 100.0),
            ("group_vision_half_angle_deg", 180.0),
        ):
            if not 0.0 <= getattr(self, name) <= hi:
                raise ValueError(f"crowd.{name} must be in [0, {hi:g}], got {getattr(self, name)}")
        xmin, ymin, xmax, ymax = self.region
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"crowd.region must be (xmin, ymin, xmax, ymax), got {self.region}")
        if self.model != "replay":
            if self.layout == "corridor" and not self.corridor_width_m > 2 * self.footprint_m:
                what = "a group's width" if self.group_size > 1 else "the pedestrian diameter"
                raise ValueError(
                    f"corridor_width_m: must exceed {what} {2 * self.footprint_m:g} m, "
                    f"got {self.corridor_width_m:g}"
                )
            n, cap = crowd_count(self), crowd_capacity(self)
            if n > cap:
                key = "density_ppsm" if self.density_ppsm is not None else "count"
                raise ValueError(
                    f"{key}: {n} people do not fit the {self.layout} layout at separation "
                    f"{self.separation_m:g} m: at most {cap} (random sequential addition jams at "
                    f"{RSA_JAMMING_COVERAGE:.1%} of the area; never more than {MAX_CROWD_PEOPLE})"
                )

    @property
    def separation_m(self) -> float:
        """Minimum centre distance between spawned people (default 2r + 0.1 m)."""
        if self.min_separation_m is not None:
            return float(self.min_separation_m)
        return 2.0 * self.radius_m + 0.1

    @property
    def group_radius_m(self) -> float:
        """Distance of a group's outermost member from its centre ((k − 1)/2 × separation)."""
        return 0.5 * (self.group_size - 1) * self.separation_m

    @property
    def footprint_m(self) -> float:
        """Radius of the disc a spawned unit (a person, or a group) covers."""
        return self.radius_m + self.group_radius_m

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


def crowd_capacity(spec: CrowdSpec) -> int:
    """The most people ``spec.layout`` can hold at ``spec.separation_m`` (the bound a crowd is
    checked against when it is built).

    The area where centres can be placed (the region or the corridor shrunk by the radius, the
    jittered ring of the circle) times the RSA jamming coverage, over the area of one exclusion
    disc π(s/2)²; a ring thinner than a person holds what fits along its length.  Groups count
    as discs of their footprint (``group_size`` people each).  At most :data:`MAX_CROWD_PEOPLE`.
    """
    k = spec.group_size
    sep = spec.separation_m + 2.0 * spec.group_radius_m
    disc = math.pi * (0.5 * sep) ** 2
    if not disc > 0:  # no separation at all (or one that underflows): only the hard cap
        return MAX_CROWD_PEOPLE
    r = spec.footprint_m
    if spec.layout == "circle_crossing":
        length = 2.0 * math.pi * spec.circle_radius_m
        area = length * (2.0 * spec.jitter_m + sep)
        cap = max(RSA_JAMMING_COVERAGE * area / disc, length / sep)
    elif spec.layout == "corridor":
        length = max(spec.corridor_length_m - 2.0 * (r + 0.2), 0.0) + sep
        width = max(spec.corridor_width_m - 2.0 * r, 0.0) + sep
        cap = RSA_JAMMING_COVERAGE * length * width / disc
    else:
        xmin, ymin, xmax, ymax = spec.region
        w = max(xmax - xmin - 2.0 * r, 0.0) + sep
        h = max(ymax - ymin - 2.0 * r, 0.0) + sep
        cap = RSA_JAMMING_COVERAGE * w * h / disc
    return int(min(k * int(cap), MAX_CROWD_PEOPLE))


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
    """Random sequential addition of (start, goal) pairs from ``sampler(rng, m) -> (s, g)``:
    ``count`` units (people, or groups) of ``spec.footprint_m``."""
    sep = spec.separation_m + 2.0 * spec.group_radius_m
    starts = np.zeros((0, 2))
    goals = np.zeros((0, 2))
    robot_s = None if spec.robot_start is None else np.asarray(spec.robot_start, float)
    robot_g = None if spec.robot_goal is None else np.asarray(spec.robot_goal, float)
    clear = spec.clear_radius_m + spec.footprint_m
    batch = 64
    tries = 0
    max_tries = min(2000 * max(count, 1), MAX_SPAWN_CANDIDATES)
    while starts.shape[0] < count:
        if tries > max_tries:
            key = "density_ppsm" if spec.density_ppsm is not None else "count"
            unit = "groups" if spec.group_size > 1 else "people"
            raise SpawnError(
                f"crowd.{key}",
                f"could only place {starts.shape[0]} of {count} {unit} in {tries} draws "
                f"({spec.layout}, separation {sep:.2f} m, clear_radius_m {spec.clear_radius_m:g} "
                f"around robot_start/robot_goal); lower the count or density",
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
    k = spec.group_size
    units = -(-count // k)  # groups (or people when k = 1)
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
        hw = 0.5 * spec.corridor_width_m - spec.footprint_m
        if hw <= 0:
            raise ValueError("crowd.corridor_width_m must exceed the pedestrian diameter")
        end = max(hl - spec.footprint_m - 0.2, 0.0)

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
        lo = np.array([xmin, ymin]) + spec.footprint_m
        hi = np.array([xmax, ymax]) - spec.footprint_m

        def sampler(g, m):
            return g.uniform(lo, hi, (m, 2)), g.uniform(lo, hi, (m, 2))

    starts, goals = _sample_pairs(sampler, units, spec, rng, spec.layout != "corridor")
    if k == 1:
        return starts, goals
    return _line_abreast(starts, goals, count, k, spec.separation_m)


def _line_abreast(
    starts: np.ndarray, goals: np.ndarray, count: int, k: int, spacing: float
) -> Tuple[np.ndarray, np.ndarray]:
    """Members of group g (rows g·k …) side by side, ``spacing`` apart, across the group's walking
    direction through its start and goal; the last group keeps only the people left."""
    way = goals - starts
    norm = np.hypot(way[:, 0], way[:, 1])
    way = np.where((norm > 1e-9)[:, None], way / np.maximum(norm, 1e-9)[:, None], [1.0, 0.0])
    across = np.column_stack([-way[:, 1], way[:, 0]])
    slot = (np.arange(k) - 0.5 * (k - 1)) * spacing
    offsets = slot[None, :, None] * across[:, None, :]  # (groups, k, 2)
    s = (starts[:, None, :] + offsets).reshape(-1, 2)[:count]
    g = (goals[:, None, :] + offsets).reshape(-1, 2)[:count]
    return s, g


def group_ids(spec: CrowdSpec) -> np.ndarray:
    """Group id of every spawned person (P,): i // group_size (a group of one: alone)."""
    return np.arange(crowd_count(spec), dtype=np.int64) // max(spec.group_size, 1)
