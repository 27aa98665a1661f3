"""Frozen configuration of the DS planner, with thesis defaults (Coppola 2020, ch. 5 and ch. 8).

Every value that comes from the thesis says where; values the thesis leaves open are marked
"ours" with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["ModulationConfig", "PlannerConfig", "MODES", "ATTRACTORS"]

MODES = ("default", "continuous", "reference_compat")
ATTRACTORS = ("target", "side", "local", "goal")


@dataclass(frozen=True)
class ModulationConfig:
    """Parameters of the modulation M = E D E^-1 (Eq. 5.5-5.11, Alg. 2-3).

    ``mode``:
      * ``"default"``: thesis Alg. 2/3 (proportional Γ of Eq. 5.11/5.30 along the ray from the
        reference point, weights Eq. 5.17, κ-space averaging Eq. 5.19-5.24 about f), with the
        deliberate differences listed in ``pipeline/planning/README.md`` (obstacle-velocity decay,
        per-obstacle influence radius, correct ω×r sign, safe basis when a shared reference point is
        outside an obstacle, outward repulsion inside).
      * ``"continuous"``: the same field made continuous (thesis "future work", §5.5/§6): smooth
        fade at the influence radius instead of a hard cut, inside-repulsion that starts from zero
        on the boundary, weights regularised so that entering a second obstacle is continuous.
      * ``"reference_compat"``: only used by :mod:`pipeline.planning.reference_compat`.
    """

    mode: str = "default"
    gamma_power_h: int = 1  # h of Eq. 5.11 (Alg. 2 line 52: h = 1)
    gamma_c: float = 1.0  # c of Eq. 5.30 (c = 1 gives Eq. 5.11)
    tail_effect: bool = False  # True: λr < 1 also when moving away (library default; thesis figs)
    influence_radius_m: float = 3.0  # §5.2 last paragraph; value ours (= perception analysis_rad)
    influence_fade_fraction: float = 0.3  # continuous mode: fade over the last 30 % (ours)
    obstacle_velocity_decay: bool = True  # scale Eq. 5.14 velocity by exp(-(Γ-1)) (library-like)
    inside_repulsion_speed_mps: float = 0.5  # speed of the outward push inside an obstacle (ours)
    inside_ramp_gamma: float = 0.2  # continuous mode: push ramps 0 → full for Γ from 1 to 0.8
    min_basis_cos: float = 0.1  # keep r·n ≥ this so E stays invertible (ours)
    attractor_as_obstacle: bool = False  # §5.2: the attractor as obstacle N+1 with M = I
    attractor_gamma_scale_m: float = 1.0  # its Γ = 1 + ‖ξ − ξa‖ / scale (ours: thesis gives none)
    max_speed_mps: float = 0.5  # saturation after modulation (Eq. 8.3, max_ds = 0.5 m/s)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"ModulationConfig.mode must be one of {MODES}, got {self.mode!r}")
        if self.gamma_power_h < 1:
            raise ValueError("ModulationConfig.gamma_power_h must be >= 1 (h ∈ N+, Eq. 5.11)")
        if not self.gamma_c > 0:
            raise ValueError("ModulationConfig.gamma_c must be > 0 (Eq. 5.30)")
        if not self.max_speed_mps > 0:
            raise ValueError("ModulationConfig.max_speed_mps must be > 0")
        if not self.inside_ramp_gamma > 0:
            raise ValueError("ModulationConfig.inside_ramp_gamma must be > 0")


@dataclass(frozen=True)
class PlannerConfig:
    """Configuration of :class:`pipeline.planning.DSPlanner` (thesis defaults).

    ``attractor``: ``"target"`` (ξa = target centre), ``"side"`` (fixed moving attractor on the
    left/right of the target, Alg. 4), ``"local"`` (moving local attractor with angular spring,
    Alg. 5) or ``"goal"`` (the fixed ``goal_xy``).  ``side_offset_m`` is r_max of Alg. 4, i.e. the
    enlarged target radius r_target + r_robot + ε_safe = 0.3 + 0.3 + 0.2 (Eq. 8.1, ch. 8 values).
    """

    mode: str = field(
        default="default",
        metadata={
            "doc": "DS modulation: default (Alg. 2/3 with the documented fixes), continuous (discontinuity-free field, ours) or reference_compat (the reference library's field)",
            "choices": ("default", "continuous", "reference_compat"),
        },
    )
    attractor: str = field(
        default="side",
        metadata={
            "doc": "DS attractor ξa: target (the target centre), side (beside the target, Alg. 4), local (moving local attractor, Alg. 5) or goal (the scenario's [goal])",
            "choices": ATTRACTORS,
        },
    )
    side: str = field(
        default="left",
        metadata={
            "used_when": ("attractor", ("side", "local", "goal")),
            "doc": "side of the target's heading the attractor sits on while a target is seen: left or right",
            "choices": ("left", "right"),
        },
    )
    side_offset_m: float = field(
        default=0.8,
        metadata={
            "used_when": ("attractor", ("side", "local", "goal")),
            "range": "[0, 10]",
            "doc": "distance of the attractor from the target centre, r_max of Alg. 4 (0.3 + 0.3 + 0.2, Eq. 8.1) (m)",
        },
    )
    max_speed_mps: float = field(
        default=0.5,
        metadata={
            "range": "(0, 10]",
            "doc": "the modulated DS velocity is saturated at this (max_ds of Eq. 8.3) (m/s)",
        },
    )
    influence_radius_m: float = field(
        default=3.0,
        metadata={
            "range": "(0, 50]",
            "doc": "obstacles further than this from the robot do not modulate the DS (§5.2; value ours) (m)",
        },
    )
    gain: float = field(
        default=1.0,
        metadata={
            "range": "(0, 100]",
            "doc": "A of the linear DS ξ̇ = −A(ξ − ξa) (Eq. 5.25; 1 in ch. 5) (1/s)",
        },
    )
    gamma_power_h: int = field(
        default=1,
        metadata={"range": "[1, 10]", "doc": "exponent h of Γ (Eq. 5.11; Alg. 2 line 52: 1)"},
    )
    gamma_c: float = field(
        default=1.0, metadata={"range": "(0, 100]", "doc": "c of Γ (Eq. 5.30; 1 gives Eq. 5.11)"}
    )
    tail_effect: bool = field(
        default=False,
        metadata={
            "doc": "modulate also while moving away from an obstacle (the library's default; false: no modulation behind it)"
        },
    )
    robot_radius_m: float = field(
        default=0.3,
        metadata={
            "range": "[0, 5]",
            "derived": "pipeline.perception.robot_radius_m",
            "doc": "r_robot of the target's enlargement (Eq. 8.1) and of enlarge_obstacles (m); "
            "in a stack, the perception config's robot_radius_m",
        },
    )
    safety_margin_m: float = field(
        default=0.2,
        metadata={
            "range": "[0, 5]",
            "derived": "pipeline.perception.safety_margin_m",
            "doc": "ε_safe of the target's enlargement (Eq. 8.1) and of enlarge_obstacles (m); "
            "in a stack, the perception config's safety_margin_m",
        },
    )
    enlarge_obstacles: bool = field(
        default=False,
        metadata={
            "doc": "the planner adds r_robot + ε_safe to the obstacle axes (Eq. 5.32); off: perception already enlarged them"
        },
    )
    target_as_obstacle: bool = field(
        default=True,
        metadata={
            "doc": "the target is an obstacle too, radius r_target + r_robot + ε_safe (§5.10.2, Eq. 8.1)"
        },
    )
    update_reference_points: bool = field(
        default=True,
        metadata={"doc": "overlapping obstacles share one reference point per cluster (§5.8)"},
    )
    use_obstacle_velocities: bool = field(
        default=True,
        metadata={
            "doc": "the detected obstacles' linear and angular velocities enter the modulation (Eq. 5.13-5.14); "
            "false: they are taken as static, as the thesis's ch. 8 planner was given them (the target obstacle keeps the target's velocity)"
        },
    )
    obstacle_velocity_decay: bool = field(
        default=True,
        metadata={
            "doc": "an obstacle's velocity in the modulation (Eq. 5.14) fades by exp(−(Γ−1)) with distance (as the reference library)"
        },
    )
    inside_repulsion_speed_mps: float = field(
        default=0.5,
        metadata={
            "doc": "speed of the outward push while the robot is inside an obstacle (ours) (m/s)",
            "range": "[0, 10]",
        },
    )
    inside_ramp_gamma: float = field(
        default=0.2,
        metadata={
            "used_when": ("mode", ("continuous",)),
            "doc": "the inside push ramps from 0 to full as Γ falls from 1 to 1 − this",
            "range": "(0, 1]",
        },
    )
    attractor_as_obstacle: bool = field(
        default=False,
        metadata={"doc": "the attractor is obstacle N+1 with M = I in the weights (§5.2)"},
    )
    attractor_gamma_scale_m: float = field(
        default=1.0,
        metadata={
            "used_when": ("attractor_as_obstacle", (True,)),
            "doc": "the attractor's Γ = 1 + ‖ξ − ξa‖ / this (ours) (m)",
            "range": "(0, 100]",
        },
    )
    attractor_inside_policy: str = field(
        default="project",
        metadata={
            "doc": "an attractor inside an obstacle is projected out of it (project) or kept (§5.9)",
            "choices": ("project", "keep"),
        },
    )
    attractor_clearance_m: float = field(
        default=0.05,
        metadata={
            "used_when": ("attractor_inside_policy", ("project",)),
            "doc": "a projected equilibrium is placed this far outside the obstacle (ours) (m)",
            "range": "[0, 10]",
        },
    )
    k_attr: float = field(
        default=3.0,
        metadata={
            "used_when": ("attractor", ("local",)),
            "range": "[0, 100]",
            "doc": "gain pulling its angle back to the rest position, k_attr of Alg. 5 / Eq. 5.33 (1/s)",
        },
    )
    k_rep: float = field(
        default=5.0,
        metadata={
            "used_when": ("attractor", ("local",)),
            "range": "[0, 100]",
            "doc": "gain of the obstacles' push on its angle, k_rep of Alg. 5 / Eq. 5.33 (5 in ch. 6 Test 2, 6 in ch. 8)",
        },
    )
    max_theta_dot_radps: float = field(
        default=1.5,
        metadata={
            "used_when": ("attractor", ("local",)),
            "range": "(0, 50]",
            "doc": "its angular rate is clipped to this (Alg. 5 line 21; value ours) (rad/s)",
        },
    )
    max_swing_rad: float = field(
        default=3.0,
        metadata={
            "used_when": ("attractor", ("local",)),
            "range": "[0, 6.3]",
            "doc": "how far behind the rest position it may swing (ours) (rad)",
        },
    )
    max_dt_s: float = field(
        default=0.2,
        metadata={
            "used_when": ("attractor", ("local",)),
            "range": "(0, 10]",
            "doc": "the integration step of Alg. 5 is clipped to this (ours) (s)",
        },
    )

    def __post_init__(self) -> None:
        if self.mode not in ("default", "continuous", "reference_compat"):
            raise ValueError(f"PlannerConfig.mode must be one of {MODES}, got {self.mode!r}")
        if self.attractor not in ATTRACTORS:
            raise ValueError(f"PlannerConfig.attractor must be one of {ATTRACTORS}")
        if self.side not in ("left", "right"):
            raise ValueError("PlannerConfig.side must be 'left' or 'right'")
        if self.attractor_inside_policy not in ("project", "keep"):
            raise ValueError("PlannerConfig.attractor_inside_policy must be 'project' or 'keep'")
        if not self.gain > 0:
            raise ValueError("PlannerConfig.gain must be > 0 (A > 0, Eq. 5.25)")
        if not self.max_speed_mps > 0:
            raise ValueError("PlannerConfig.max_speed_mps must be > 0")

    def modulation(self) -> ModulationConfig:
        """The :class:`ModulationConfig` this planner configuration implies.

        In ``"reference_compat"`` mode the planner's velocity comes from
        :func:`pipeline.planning.reference_compat.compat_field` (library semantics, Euclidean Γ,
        tail effect on, then saturation); this config is then only used for the diagnostics
        (Γ, weights) and is the default one with ``tail_effect=True``.
        """
        mode = "default" if self.mode == "reference_compat" else self.mode
        return ModulationConfig(
            mode=mode,
            gamma_power_h=self.gamma_power_h,
            gamma_c=self.gamma_c,
            tail_effect=True if self.mode == "reference_compat" else self.tail_effect,
            influence_radius_m=self.influence_radius_m,
            obstacle_velocity_decay=self.obstacle_velocity_decay,
            inside_repulsion_speed_mps=self.inside_repulsion_speed_mps,
            inside_ramp_gamma=self.inside_ramp_gamma,
            attractor_as_obstacle=self.attractor_as_obstacle,
            attractor_gamma_scale_m=self.attractor_gamma_scale_m,
            max_speed_mps=self.max_speed_mps,
        )
