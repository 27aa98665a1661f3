"""Configuration of the baseline robot policies (ORCA, social force, DWA) and of their velocity tracker.

Every policy takes its speed limits, accelerations and control period from the control config
(``pipeline.control``: the robot's Table 6.1 limits, derived from ``[robot]``), its attractor and
its cruising speed from the planner config (``pipeline.planning``: the attractor of Alg. 4/5 or
the goal, ``max_speed_mps`` = max_ds of Eq. 8.3): one definition of each, so that the policies
compare at the same speed towards the same point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "TrackerConfig",
    "DsMpcPolicyConfig",
    "OrcaPolicyConfig",
    "SocialForcePolicyConfig",
    "DwaConfig",
    "PoliciesConfig",
]


def _check_positive(obj, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name}: must be finite and > 0, got {value!r}")


def _check_nonnegative(obj, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{name}: must be finite and >= 0, got {value!r}")


@dataclass(frozen=True)
class TrackerConfig:
    """The unicycle controller that tracks a holonomic policy's velocity (ORCA, social force).

    The proportional law of ``pipeline.control.go_to_goal`` (heading error e, ω = k_ω e, v = ‖u‖
    max(cos e, 0)) inside the real-time guard, so limits, fallbacks and faults are the stack's.
    """

    k_omega: float = field(
        default=2.0,
        metadata={
            "range": "(0, 100]",
            "doc": "heading-error gain of the unicycle tracking the policy's velocity, ω = k_ω e (1/s)",
        },
    )

    def __post_init__(self) -> None:
        _check_positive(self, "k_omega")


@dataclass(frozen=True)
class OrcaPolicyConfig:
    """The robot as an ORCA agent (van den Berg et al. 2011) on the tracked obstacles.

    Tracked obstacles (``track_id`` ≥ 0) are agents moving at their estimated velocity with
    ``responsibility`` (½: CrowdNav's reciprocal assumption, the people avoid too; 1: the robot
    avoids alone); untracked ones (walls, furniture) are static.  The obstacles come enlarged by
    r_robot + ε_safe (Eq. 8.4), so the agent's own radius defaults to 0.  Neighbour distance,
    neighbour count and time horizons are CrowdNav's RVO2 set-up; ``time_step_s`` is RVO2's time
    step (CrowdNav: 0.25 s), used by the "already colliding" case.
    """

    responsibility: float = field(
        default=0.5,
        metadata={
            "range": "(0, 1]",
            "doc": "share of the avoidance the robot takes (0.5: reciprocal, 1: the robot avoids alone)",
        },
    )
    neighbor_dist_m: float = field(
        default=10.0,
        metadata={"range": "(0, 100]", "doc": "obstacles within this are neighbours (m)"},
    )
    max_neighbors: int = field(
        default=10,
        metadata={
            "range": "[0, 1000]",
            "doc": "at most this many nearest neighbours are considered",
        },
    )
    time_horizon_s: float = field(
        default=5.0,
        metadata={"range": "(0, 60]", "doc": "time horizon against moving obstacles (s)"},
    )
    time_horizon_obst_s: float = field(
        default=5.0,
        metadata={"range": "(0, 60]", "doc": "time horizon against static obstacles (s)"},
    )
    radius_m: float = field(
        default=0.0,
        metadata={
            "range": "[0, 5]",
            "doc": "agent radius added on top of the obstacles' enlargement (m; 0: the enlargement covers the robot)",
        },
    )
    safety_margin_m: float = field(
        default=0.0, metadata={"range": "[0, 5]", "doc": "extra margin added to radius_m (m)"}
    )
    time_step_s: float = field(
        default=0.25,
        metadata={
            "range": "(0, 10]",
            "doc": "RVO2 time step, used when already colliding (s)",
        },
    )

    def __post_init__(self) -> None:
        _check_positive(
            self,
            "responsibility",
            "neighbor_dist_m",
            "time_horizon_s",
            "time_horizon_obst_s",
            "time_step_s",
        )
        _check_nonnegative(self, "radius_m", "safety_margin_m")
        if not 0 < self.responsibility <= 1:
            raise ValueError("responsibility: must be in (0, 1]")
        if self.max_neighbors < 0:
            raise ValueError("max_neighbors: must be >= 0")


@dataclass(frozen=True)
class SocialForcePolicyConfig:
    """The robot as a social-force agent (Helbing & Molnár 1995; Helbing, Farkas & Vicsek 2000).

    The agent's velocity integrates goal relaxation (towards the preferred velocity, ``tau``) and
    the repulsion of every obstacle (surface distance to its enlarged outline, so the agent is a
    point): the same terms as the simulated pedestrians (``crowd_models.social_force``), with the
    pedestrians' parameters by default.  Semi-implicit Euler in sub-steps of at most
    ``max_substep_s`` (the body force is stiff); the speed is capped at the cruising speed.
    """

    relaxation_time_s: float = field(
        default=0.5,
        metadata={
            "range": "(0, 10]",
            "doc": "relaxation time τ towards the desired velocity (s)",
        },
    )
    strength_mps2: float = field(
        default=7.0,
        metadata={
            "range": "[0, 1000]",
            "doc": "repulsion strength A of a person (m/s²)",
        },
    )
    range_m: float = field(
        default=0.3,
        metadata={"range": "(0, 10]", "doc": "repulsion range B of a person (m)"},
    )
    wall_strength_mps2: float = field(
        default=50.0,
        metadata={
            "range": "[0, 1000]",
            "doc": "repulsion strength of untracked obstacles (walls, furniture) (m/s²)",
        },
    )
    wall_range_m: float = field(
        default=0.2,
        metadata={
            "range": "(0, 10]",
            "doc": "repulsion range of untracked obstacles (m)",
        },
    )
    body_stiffness_ps2: float = field(
        default=1500.0,
        metadata={
            "range": "[0, 1e5]",
            "doc": "body compression force k/m on overlap (1/s²)",
        },
    )
    friction_coeff_pmps: float = field(
        default=3000.0,
        metadata={
            "range": "[0, 1e5]",
            "doc": "sliding friction κ/m on overlap (1/(m·s))",
        },
    )
    fov_half_angle_rad: float = field(
        default=math.radians(100.0),
        metadata={
            "range": "[0, 3.1416]",
            "doc": "half angle of the visual field (rad; 100°)",
        },
    )
    behind_weight: float = field(
        default=0.5,
        metadata={
            "range": "[0, 1]",
            "doc": "weight of the forces from outside the visual field",
        },
    )
    evasion_gain: float = field(
        default=0.7,
        metadata={
            "range": "[0, 10]",
            "doc": "gain of the side-step around what is ahead",
        },
    )
    right_bias: float = field(
        default=0.1,
        metadata={
            "range": "[0, 1]",
            "doc": "side-step ties are broken to the right by this",
        },
    )
    interaction_cutoff_m: float = field(
        default=3.0,
        metadata={
            "range": "(0, 50]",
            "doc": "obstacles further than this are ignored (m)",
        },
    )
    max_substep_s: float = field(
        default=0.025,
        metadata={
            "range": "(0, 1]",
            "doc": "integration sub-step of the force model (s)",
        },
    )

    def __post_init__(self) -> None:
        _check_positive(
            self,
            "relaxation_time_s",
            "range_m",
            "wall_range_m",
            "interaction_cutoff_m",
            "max_substep_s",
        )
        _check_nonnegative(
            self,
            "strength_mps2",
            "wall_strength_mps2",
            "body_stiffness_ps2",
            "friction_coeff_pmps",
            "fov_half_angle_rad",
            "behind_weight",
            "evasion_gain",
            "right_bias",
        )


@dataclass(frozen=True)
class DwaConfig:
    """Dynamic-window approach (Fox, Burgard & Thrun 1997) on the unicycle.

    Each step samples ``v_samples`` × ``omega_samples`` commands (v, ω) in the window reachable
    from the last command within one control period at the Table 6.1 accelerations (and within the
    speed limits; v ≥ 0 and ≤ the cruising speed), forward-simulates each arc over ``horizon_s``
    in steps of ``sim_dt_s`` against the obstacles moving at their estimated velocities, drops the
    inadmissible ones (deeper into an enlarged outline than now within the horizon, or a speed
    that cannot stop within the clearance at the deceleration limit) and maximises
    ``heading_weight`` · heading + ``clearance_weight`` · clearance + ``velocity_weight`` · velocity
    (each in [0, 1]: heading 1 − |bearing error to the attractor at the arc's end| / π, clearance
    min(clearance, ``clearance_cap_m``) / cap, velocity 1 − |v − v_pref| / v_cruise with v_pref the
    preferred speed towards the attractor; it outweighs the clearance so that the robot does not
    stand still in front of an obstacle it could drive round).  No admissible command → the one
    with the largest clearance.
    """

    v_samples: int = field(
        default=11, metadata={"range": "[2, 200]", "doc": "samples of v in the dynamic window"}
    )
    omega_samples: int = field(
        default=21, metadata={"range": "[2, 200]", "doc": "samples of ω in the dynamic window"}
    )
    horizon_s: float = field(
        default=2.0,
        metadata={"range": "(0, 20]", "doc": "forward-simulation horizon of each sample (s)"},
    )
    sim_dt_s: float = field(
        default=0.1, metadata={"range": "(0, 1]", "doc": "forward-simulation step (s)"}
    )
    heading_weight: float = field(
        default=1.0,
        metadata={"range": "[0, 100]", "doc": "weight of the heading-to-attractor term"},
    )
    clearance_weight: float = field(
        default=0.3, metadata={"range": "[0, 100]", "doc": "weight of the clearance term"}
    )
    velocity_weight: float = field(
        default=1.0, metadata={"range": "[0, 100]", "doc": "weight of the forward-speed term"}
    )
    clearance_cap_m: float = field(
        default=1.0, metadata={"range": "(0, 20]", "doc": "clearance counts up to this (m)"}
    )
    predict_motion: bool = field(
        default=True,
        metadata={
            "doc": "tracked obstacles move at their estimated velocity over the horizon "
            "(false: static, as in Fox et al. 1997)"
        },
    )

    def __post_init__(self) -> None:
        _check_positive(self, "horizon_s", "sim_dt_s", "clearance_cap_m")
        _check_nonnegative(self, "heading_weight", "clearance_weight", "velocity_weight")
        if self.v_samples < 2 or self.omega_samples < 2:
            raise ValueError("v_samples, omega_samples: must be >= 2")
        if self.sim_dt_s > self.horizon_s:
            raise ValueError("sim_dt_s: must be <= horizon_s")


@dataclass(frozen=True)
class DsMpcPolicyConfig:
    """The thesis stack's optional footprint speed governor (ours; the thesis has none).

    With ``speed_governor`` on, each command (v, ω) of the controller is scaled by the largest
    s ∈ [0, 1] that keeps every point of the robot's real outline approaching every obstacle at
    most ``closing_rate_per_s`` times the gap between the outline and the obstacle: a first-order
    control-barrier condition on the footprint that keeps the path's curvature
    (:mod:`pipeline.policy.governor`)."""

    speed_governor: bool = field(
        default=False,
        metadata={
            "doc": "scale each command so that the footprint approaches no obstacle faster than closing_rate_per_s × the gap (ours)"
        },
    )
    closing_rate_per_s: float = field(
        default=1.0,  # 0.5: as few contacts, goal at 0.15 people/m² in 3 of 5 seeds (1.0: 5)
        metadata={
            "range": "(0, 100]",
            "doc": "speed governor: allowed approach speed per metre of gap, α (1/s)",
        },
    )

    def __post_init__(self) -> None:
        _check_positive(self, "closing_rate_per_s")


@dataclass(frozen=True)
class PoliciesConfig:
    """Parameters of each policy ``pipeline.policy`` can select (the thesis stack's are
    ``pipeline.planning`` and ``pipeline.control``)."""

    tracker: TrackerConfig = field(
        default_factory=TrackerConfig, metadata={"used_when": ("policy", ("orca", "social_force"))}
    )
    ds_mpc: DsMpcPolicyConfig = field(
        default_factory=DsMpcPolicyConfig, metadata={"used_when": ("policy", ("ds_mpc",))}
    )
    orca: OrcaPolicyConfig = field(
        default_factory=OrcaPolicyConfig, metadata={"used_when": ("policy", ("orca",))}
    )
    social_force: SocialForcePolicyConfig = field(
        default_factory=SocialForcePolicyConfig,
        metadata={"used_when": ("policy", ("social_force",))},
    )
    dwa: DwaConfig = field(default_factory=DwaConfig, metadata={"used_when": ("policy", ("dwa",))})
