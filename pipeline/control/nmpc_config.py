"""Configuration of the nMPC controllers (thesis §6.4 position, §6.5 velocity): frozen dataclasses,
thesis defaults; where a default deliberately differs from the thesis its field says so and why."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = [
    "SOLVERS",
    "RTI_QP_SOLVERS",
    "HEADING_METHODS",
    "GAIN_SETS",
    "VelocityGains",
    "DirectionRuleConfig",
    "NmpcVelocityConfig",
    "NmpcPositionConfig",
]

SOLVERS = ("fatrop", "ipopt", "rti")
RTI_QP_SOLVERS = ("hpipm", "qrqp", "osqp", "proxqp")
HEADING_METHODS = ("velocity", "target", "sigmoid")


@dataclass(frozen=True)
class VelocityGains:
    """Gains of the velocity nMPC cost (Eq. 6.48, 6.62): G_θ = q_θ², G_V = q_V², G_u = R·R."""

    q_theta: float = 1.0
    q_vx: float = 10.0
    q_vy: float = 10.0
    r_v: float = 0.5
    r_omega: float = 0.5


#: The two gain sets: thesis Test 2/3 (Eq. 6.65, stabilized-feedback gains) and the later tuned set.
GAIN_SETS = {
    # Eq. 6.65, the gains of §6.5.1 Tests 2-4 and of ch. 8's first runs
    "thesis": VelocityGains(q_theta=1.0, q_vx=10.0, q_vy=10.0, r_v=0.5, r_omega=0.5),
    # Eq. 6.63, §6.5.1 Test 1 with every Table 6.1 constraint: a stronger heading weight
    "eq_6_63": VelocityGains(q_theta=2.0, q_vx=10.0, q_vy=10.0, r_v=0.5, r_omega=0.5),
    "tuned": VelocityGains(q_theta=4.0, q_vx=8.0, q_vy=8.0, r_v=0.5, r_omega=1.5),
}


@dataclass(frozen=True)
class DirectionRuleConfig:
    """The direction-of-travel rule's parameters (``pipeline.control.references``), one
    definition for both nMPC forms; each form has its own ``travel_direction`` switch."""

    direction_trigger_rad: float = field(
        default=2.356,
        metadata={
            "used_when": ("travel_direction", (True,)),
            "doc": "facing further than this from θ_ref counts as facing away (rad; 3π/4)",
            "range": "[0, 3.1416]",
        },
    )
    direction_margin_rad: float = field(
        default=0.2,
        metadata={
            "used_when": ("travel_direction", (True,)),
            "doc": "band around ±π/2 from θ_ref in which the DS implies no direction (rad)",
            "range": "[0, 3.1416]",
        },
    )
    direction_reversing_mps: float = field(
        default=0.05,
        metadata={
            "used_when": ("travel_direction", (True,)),
            "doc": "v below minus this counts as reversing (m/s)",
            "range": "[0, 10]",
        },
    )
    direction_reversing_s: float = field(
        default=3.0,
        metadata={
            "used_when": ("travel_direction", (True,)),
            "doc": "reversing while facing away this long makes the robot turn round (s)",
            "range": "[0, 600]",
        },
    )


@dataclass(frozen=True)
class NmpcVelocityConfig(DirectionRuleConfig):
    """nMPC velocity control (§6.5, Eq. 6.46–6.61).

    ``heading``: "velocity" (Eq. 6.49), "target" (Eq. 6.50, uses
    ``PlannerOutput.attractor_velocity`` as the target's velocity) or "sigmoid" (Eq. 6.51–6.53,
    slope ``sigmoid_s``, half distance ``sigmoid_n``).  ``gain_set`` names an entry of
    :data:`GAIN_SETS` ("thesis" | "eq_6_63" | "tuned").  ``accel_weight`` penalises the accelerations
    ‖a_k‖² (not in the thesis, whose R weighs the commands, not their rate): 0.1 halves the
    derivative cost of Eq. 6.21 under the thesis noise in the ch. 6 ellipse scenario (1519 → 664
    at N = 20, 906 → 440 at N = 7) with the same path and goal; from ≈0.2 the short horizon
    N = 7 starts to oscillate on a moving target (0.5: ω std 1.1 rad/s), so keep it ≤ 0.1;
    0 gives the literal thesis cost.  ``reverse_flip``: the thesis says "θ_mod = −θ_mod" when |θ_mod − θ_target| > π/2;
    negating an angle has no geometric meaning, we read it as "drive backwards" (θ_mod + π).
    ``travel_direction`` (not in the thesis, on by default): when the DS implies forward travel
    for the heading reference, the solve restricts v to forward on a cold start (the first solve,
    or the one after a failure) unless the robot faces more than ``direction_trigger_rad`` away
    from θ_ref, and makes the robot turn round (v restricted, heading weighted
    like the velocity) once it has reversed (v < −``direction_reversing_mps``) facing more than
    ``direction_trigger_rad`` away from θ_ref for ``direction_reversing_s``, until it faces within
    π/2 of θ_ref
    (:func:`~pipeline.control.references.travel_direction`; braking from the current speed stays
    feasible).  The thesis cost is symmetric under (v, θ) → (−v, θ + π); with the thesis gains
    (q_θ = 1 against q_V = 10) the heading term cannot pay for the ≈2 s turn round within the
    horizon, and the first solve from rest picks its branch from the DS alone: without the rule,
    on the §6.5.1 moving target N = 15 and 20 start backwards and keep reversing, heading π off,
    and the default N = 20 reverses through the whole demo.  ``False`` is the literal thesis cost.
    """

    heading: str = field(
        default="velocity",
        metadata={
            "doc": "heading reference: velocity (Eq. 6.49), target (Eq. 6.50, the target's velocity) or sigmoid (Eq. 6.51-6.53)",
            "choices": HEADING_METHODS,
        },
    )
    gain_set: str = field(
        default="thesis",
        metadata={
            "doc": "weights Q, R: thesis, eq_6_63 or tuned (pipeline.control.config GAIN_SETS)",
            "choices": tuple(GAIN_SETS),
        },
    )
    sigmoid_s: float = field(
        default=20.0,
        metadata={
            "used_when": ("heading", ("sigmoid",)),
            "doc": "slope s of the sigmoid heading, Eq. 6.51-6.53 (1/m)",
            "range": "(0, 1000]",
        },
    )
    sigmoid_n: float = field(
        default=0.5,
        metadata={
            "used_when": ("heading", ("sigmoid",)),
            "doc": "half-way distance n of the sigmoid heading, Eq. 6.51-6.53 (m)",
            "range": "(0, 100]",
        },
    )
    accel_weight: float = field(
        default=0.1,
        metadata={
            "doc": "weight of the accelerations ‖a_k‖² in the cost (not in the thesis; 0: the literal thesis cost)",
            "range": "[0, 1e4]",
        },
    )
    reverse_flip: bool = field(
        default=True,
        metadata={
            "doc": "when |θ_mod − θ_target| > π/2 drive backwards (θ_mod + π), our reading of the thesis' θ_mod = −θ_mod"
        },
    )
    min_speed_for_heading_mps: float = field(
        default=0.02,
        metadata={
            "doc": "below this DS speed the heading reference is the robot's current heading (m/s)",
            "range": "[0, 10]",
        },
    )
    jerk_limits: bool = field(
        default=False, metadata={"doc": "enforce the Table 6.1 jerk limits (Eq. 6.58-6.59)"}
    )
    jerk_scope: str = field(
        default="plan",
        metadata={
            "used_when": ("jerk_limits", (True,)),
            "doc": "bound the jerk over the plan (Eq. 6.58 literally) or of the applied command only (applied)",
            "choices": ("applied", "plan"),
        },
    )
    travel_direction: bool = field(
        default=True,
        metadata={
            "doc": "choose forward travel on a cold start and turn round after long reversals (ours; false: the literal thesis cost)"
        },
    )


@dataclass(frozen=True)
class NmpcPositionConfig(DirectionRuleConfig):
    """nMPC position control (§6.4, Eq. 6.28–6.42, Q = diag(10, 10, 0.1), R = 0: Eq. 6.44–6.45).

    Reference (Eq. 6.31–6.32): the thesis uses one pose ``ξ + dt·ξ̇`` for the whole horizon.  With
    ``reference = "ramp"`` (default) stage k gets ``ξ + (k + lookahead_steps)·dt·ξ̇``: the DS
    integrated along the horizon, which tracks the DS speed instead of creeping towards a point
    2.5 cm ahead.  ``reference = "next_pose"`` is the thesis's literal choice.
    ``accel_weight``: see :class:`NmpcVelocityConfig`; ≈0 (R = 0 in the thesis) by default: 0.05
    cuts the Eq. 6.21 derivative cost under noise from ≈1550 to ≈420 at N = 20, but any value
    ≥ 0.01 makes N = 7 oscillate on a moving target (measured), so it is opt-in here.
    ``travel_direction``: the rule of :class:`NmpcVelocityConfig` (same parameters, θ_ref =
    atan2(ξ̇); while turning round q_θ² is raised to q_x²).  The position cost has no term
    that tells forwards from backwards either (q_θ = 0.1): on the §6.5.1 moving target the
    position form reverses most of the run.  Off by default, so §6.4's scenarios stay as measured.
    """

    q_x: float = field(
        default=10.0,
        metadata={
            "doc": "weight of the x error (Q = diag(q_x, q_y, q_θ), Eq. 6.44)",
            "range": "[0, 1e4]",
        },
    )
    q_y: float = field(
        default=10.0, metadata={"doc": "weight of the y error (Eq. 6.44)", "range": "[0, 1e4]"}
    )
    q_theta: float = field(
        default=0.1, metadata={"doc": "weight of the heading error (Eq. 6.44)", "range": "[0, 1e4]"}
    )
    r_v: float = field(
        default=0.0,
        metadata={"doc": "weight of v in the cost (R, Eq. 6.45; thesis 0)", "range": "[0, 1e4]"},
    )
    r_omega: float = field(
        default=0.0,
        metadata={"doc": "weight of ω in the cost (R, Eq. 6.45; thesis 0)", "range": "[0, 1e4]"},
    )
    reference: str = field(
        default="ramp",
        metadata={
            "doc": "pose reference: ramp (the DS integrated along the horizon, ours) or next_pose (one pose ξ + dt·ξ̇, Eq. 6.31-6.32)",
            "choices": ("ramp", "next_pose"),
        },
    )
    lookahead_steps: int = field(
        default=1,
        metadata={
            "used_when": ("reference", ("ramp",)),
            "doc": "stage k tracks ξ + (k + this)·dt·ξ̇",
            "range": "[0, 100]",
        },
    )
    accel_weight: float = field(
        default=1e-3,
        metadata={
            "doc": "weight of the accelerations ‖a_k‖² in the cost (≈0: R = 0 in the thesis; from 0.01 N = 7 oscillates)",
            "range": "[0, 1e4]",
        },
    )
    jerk_limits: bool = field(
        default=False,
        metadata={"doc": "enforce the Table 6.1 jerk limits (Eq. 6.39-6.40, §6.4 Test 3)"},
    )
    jerk_scope: str = field(
        default="plan",
        metadata={
            "used_when": ("jerk_limits", (True,)),
            "doc": "bound the jerk over the plan (Eq. 6.39 literally) or of the applied command only (applied)",
            "choices": ("applied", "plan"),
        },
    )
    travel_direction: bool = field(
        default=False,
        metadata={
            "doc": "the velocity form's direction-of-travel rule (nmpc_velocity.travel_direction): forward on a cold start, "
            "turn round after long reversals (ours; off by default so §6.4's scenarios stay as measured)"
        },
    )
