"""Configuration of the low-level controllers (thesis ch. 6): frozen dataclasses, thesis defaults.

Where a default deliberately differs from the thesis the field's comment says so and why.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Tuple

from pipeline.control.go_to_goal import GoToGoalConfig
from pipeline.control.nmpc_config import (
    GAIN_SETS,
    HEADING_METHODS,
    RTI_QP_SOLVERS,
    SOLVERS,
    DirectionRuleConfig,
    NmpcPositionConfig,
    NmpcVelocityConfig,
    VelocityGains,
)
from pipeline.types import CONTROL_PERIOD_S, DEADLINE_MS, RobotLimits

__all__ = [
    "CONTROLLERS",
    "SOLVERS",
    "HEADING_METHODS",
    "GAIN_SETS",
    "VelocityGains",
    "DirectionRuleConfig",
    "RTI_QP_SOLVERS",
    "NmpcVelocityConfig",
    "NmpcPositionConfig",
    "BoundedMpcConfig",
    "StabilizedFeedbackConfig",
    "FlatnessConfig",
    "FaultInjection",
    "ControlConfig",
]

CONTROLLERS = (
    "nmpc_velocity",
    "nmpc_position",
    "bounded_mpc",
    "stabilized_feedback",
    "flatness",
    "go_to_goal",
)
MODULATE_AT = ("centre", "look_ahead")


@dataclass(frozen=True)
class BoundedMpcConfig:
    """MPC with input bounding via feedback linearisation of a point P (§6.6, Eq. 6.70–6.79).

    ``epsilon_m``: distance of P ahead of the centre (thesis: 0.2 = ε_safe; 0.05 / 0.1 tested).
    Q = Q_N = I, R = 0.1·I (Eq. 6.79).  ``modulate_at``: the stack evaluates the DS at the robot
    centre (``"centre"``, default: ``plan.xi_dot`` is used as V_P, an approximation of O(ε)) or
    at P (``"look_ahead"``: the thesis's V_P = ξ̇(P), Eq. 6.71;
    :func:`~pipeline.control.bounded_mpc.planning_state`).
    """

    epsilon_m: float = field(
        default=0.2,
        metadata={
            "doc": "distance of the linearised point P ahead of the robot centre (ε, Eq. 6.70; thesis 0.2) (m)",
            "range": "(0, 5]",
        },
    )
    modulate_at: str = field(
        default="centre",
        metadata={
            "doc": "where the DS is evaluated and modulated: centre (the robot centre, V_P ≈ ξ̇(centre)) "
            "or look_ahead (the point P ε ahead, V_P = ξ̇(P) as in §6.6, Eq. 6.70-6.71)",
            "choices": MODULATE_AT,
        },
    )
    q_v: float = field(
        default=1.0,
        metadata={"doc": "weight of the v tracking error (Q, Eq. 6.79)", "range": "[0, 1e4]"},
    )
    q_omega: float = field(
        default=1.0,
        metadata={"doc": "weight of the ω tracking error (Q, Eq. 6.79)", "range": "[0, 1e4]"},
    )
    qn_v: float = field(
        default=1.0,
        metadata={
            "doc": "terminal weight of the v tracking error (Q_N, Eq. 6.79)",
            "range": "[0, 1e4]",
        },
    )
    qn_omega: float = field(
        default=1.0,
        metadata={
            "doc": "terminal weight of the ω tracking error (Q_N, Eq. 6.79)",
            "range": "[0, 1e4]",
        },
    )
    r_a: float = field(
        default=0.1,
        metadata={
            "doc": "weight of the linear acceleration input (R, Eq. 6.79)",
            "range": "[0, 1e4]",
        },
    )
    r_alpha: float = field(
        default=0.1,
        metadata={
            "doc": "weight of the angular acceleration input (R, Eq. 6.79)",
            "range": "[0, 1e4]",
        },
    )
    eps_abs: float = field(
        default=1e-4, metadata={"doc": "OSQP absolute tolerance", "range": "(0, 1]"}
    )
    eps_rel: float = field(
        default=1e-4, metadata={"doc": "OSQP relative tolerance", "range": "(0, 1]"}
    )
    max_iter: int = field(
        default=4000, metadata={"doc": "OSQP iteration cap", "range": "[1, 100000]"}
    )


@dataclass(frozen=True)
class StabilizedFeedbackConfig:
    """Stabilized feedback (Khoukhi & Shahab [27]; §6.2, Eq. 6.14–6.19).

    ``k1, k2, k3`` default to the DS-tracking set of Test 3/4 (1.5, 1.8, 2.5); Test 1 uses
    (0.1, 0.3, 1.5).  ``bound_gamma`` wraps γ_e (and δ_e) to [−π, π) (the fix of Test 2);
    ``gamma_eps`` switches to Eq. 6.19 when |γ_e| is below it.  Fed by a DS the goal pose is
    ``ξ + lookahead_s·ξ̇`` with heading atan2(ξ̇) (thesis: one step ahead, lookahead = dt,
    which barely moves the robot; see :class:`~pipeline.control.config.ControlConfig`).
    """

    k1: float = field(
        default=1.5,
        metadata={
            "doc": "gain k1 of v = k1 ρ cos γ (Eq. 6.18; Test 3/4: 1.5, Test 1: 0.1)",
            "range": "(0, 100]",
        },
    )
    k2: float = field(
        default=1.8,
        metadata={
            "doc": "gain k2 of the γ term of ω (Eq. 6.18; Test 3/4: 1.8, Test 1: 0.3)",
            "range": "(0, 100]",
        },
    )
    k3: float = field(
        default=2.5,
        metadata={
            "doc": "gain k3 of the δ term of ω (Eq. 6.18-6.19; Test 3/4: 2.5, Test 1: 1.5)",
            "range": "(0, 100]",
        },
    )
    bound_gamma: bool = field(
        default=True, metadata={"doc": "wrap γ_e and δ_e to [−π, π) (the fix of §6.2 Test 2)"}
    )
    gamma_eps: float = field(
        default=1e-6,
        metadata={"doc": "below this |γ_e| the law switches to Eq. 6.19 (rad)", "range": "[0, 1]"},
    )
    lookahead_s: float = field(
        default=1.0,
        metadata={
            "doc": "the goal pose is ξ + lookahead_s·ξ̇ with heading atan2(ξ̇) (thesis: one control period) (s)",
            "range": "(0, 100]",
        },
    )


@dataclass(frozen=True)
class FlatnessConfig:
    """Differential flatness (§6.1, Eq. 6.7–6.13).

    The next pose is the DS integrated over ``T = n_step·dt`` (thesis Test 3: n_step = 1, 10, 100),
    heading atan2(ξ̇).  ``k`` is k_i = k_f of Eq. 6.9–6.12; ``k = 0`` (default) chooses
    k = ‖ξ_f − ξ_i‖ (about the path length), which makes the initial speed ‖ξ̇‖ when aligned; the
    thesis's k = 10 makes v = k/T huge (its conclusion: "unusable").
    """

    n_step: int = field(
        default=10,
        metadata={
            "doc": "the next pose is the DS integrated over n_step control periods (§6.1 Test 3: 1, 10, 100)",
            "range": "[1, 1000]",
        },
    )
    k: float = field(
        default=0.0,
        metadata={
            "doc": "k_i = k_f of Eq. 6.9-6.12 (0: ‖ξ_f − ξ_i‖, about the path length; thesis 10) (m)",
            "range": "[0, 1000]",
        },
    )


@dataclass(frozen=True)
class FaultInjection:
    """Deterministic fault injection for robustness tests (no monkeypatching needed).

    Step indices count calls to ``step`` since the last ``reset`` (0-based).
    ``fail_steps``: the solver is reported failed; ``nan_steps``: the solution is replaced by NaN;
    ``delay_steps``: the solve takes ``delay_ms`` longer, an overrun when that exceeds the deadline
    (added to the modelled compute time, or slept with ``deadline_clock = "wall"``); ``raise_steps``: the solve raises an exception.
    """

    fail_steps: Tuple[int, ...] = field(
        default=(),
        metadata={
            "doc": "controller steps (0-based since reset) whose solve is reported failed",
            "range": "[0, 1e9]",
        },
    )
    nan_steps: Tuple[int, ...] = field(
        default=(),
        metadata={"doc": "controller steps whose solution is replaced by NaN", "range": "[0, 1e9]"},
    )
    delay_steps: Tuple[int, ...] = field(
        default=(),
        metadata={"doc": "controller steps whose solve takes delay_ms longer", "range": "[0, 1e9]"},
    )
    delay_ms: float = field(
        default=0.0,
        metadata={
            "doc": "extra solve time on delay_steps: modelled, or slept with deadline_clock = wall (ms)",
            "range": "[0, 1e4]",
        },
    )
    raise_steps: Tuple[int, ...] = field(
        default=(),
        metadata={"doc": "controller steps whose solve raises an exception", "range": "[0, 1e9]"},
    )


@dataclass(frozen=True)
class ControlConfig:
    """Top-level low-level control configuration (thesis ch. 6; frequencies of Table 6.2).

    ``solver`` "fatrop" (default: solved to convergence), "rti" (real-time iteration,
    ``rti_iterations`` Gauss–Newton SQP steps per control step on a QP solved by ``rti_qpsol``,
    HPIPM by default; a cold start runs 5, see :mod:`pipeline.control.rti`) or "ipopt"
    (exact Hessian: the thesis baseline).  ``jit`` compiles the NLP functions to C in every
    process (build 3–7 s; off by default); ``codegen`` (on by default: the solves are
    bit-identical) compiles them once per machine and caches the library
    (:mod:`pipeline.control.codegen`).  ``max_iter`` bounds the solver's work so that an
    overrun is bounded.
    """

    controller: str = field(
        default="nmpc_velocity",
        metadata={
            "choices": CONTROLLERS,
            "doc": "low-level controller: nmpc_velocity (§6.5), nmpc_position (§6.4), bounded_mpc (§6.6), stabilized_feedback (§6.2), flatness (§6.1) or go_to_goal (proportional baseline)",
        },
    )
    horizon: int = field(
        default=20,
        metadata={"range": "[1, 100]", "doc": "MPC horizon N, in control periods"},
    )
    # Set by whoever wires the pipeline to a robot (experiments/: the robot spec, the control
    # period sim.physics.control_dt_s and the step deadline pipeline.deadline_ms); the defaults
    # serve standalone use.
    dt_s: float = field(default=CONTROL_PERIOD_S, metadata={"derived": "sim.physics.control_dt_s"})
    integrator: str = field(
        default="rk4",
        metadata={
            "choices": ("euler", "rk4"),
            "doc": "discretisation of the unicycle in the MPC: euler or rk4",
        },
    )
    solver: str = field(
        default="fatrop",
        metadata={
            "choices": SOLVERS,
            "doc": "NLP solver of the nMPC: fatrop (to convergence), rti (real-time iteration) or ipopt (exact Hessian, the thesis baseline)",
        },
    )
    warm_start: bool = field(
        default=True,
        metadata={"doc": "start each solve from the previous solution shifted by one step"},
    )
    deadline_ms: float = field(default=DEADLINE_MS, metadata={"derived": "pipeline.deadline_ms"})
    deadline_clock: str = field(default="model", metadata={"derived": "pipeline.deadline_clock"})
    model_solve_ms: float = field(default=0.0, metadata={"derived": "pipeline.model_solve_ms"})
    limits: RobotLimits = field(default=RobotLimits(), metadata={"derived": "robot"})
    jit: bool = field(
        default=False,
        metadata={
            "doc": "compile the NLP functions to C in this process (3-7 s build in every process; codegen caches them instead)"
        },
    )
    codegen: bool = field(
        default=True,
        metadata={
            "used_when": (
                ("controller", ("nmpc_velocity", "nmpc_position")),
                ("solver", ("fatrop", "ipopt")),
            ),
            "doc": "evaluate the NLP functions from C compiled once per machine (the first build takes a few seconds), cached in $QOLO_CASADI_CACHE (default ~/.cache/qolo/casadi); without a C compiler the in-memory functions are used",
        },
    )
    max_iter: int = field(
        default=100,
        metadata={"range": "[1, 1000]", "doc": "solver iteration cap; bounds an overrun"},
    )
    tol: float = field(
        default=1e-6, metadata={"range": "(0, 1]", "doc": "solver convergence tolerance"}
    )
    rti_qpsol: str = field(
        default="hpipm",
        metadata={
            "used_when": (("controller", ("nmpc_velocity", "nmpc_position")), ("solver", ("rti",))),
            "choices": RTI_QP_SOLVERS,
            "doc": "QP solver of each SQP step",
        },
    )
    rti_iterations: int = field(
        default=1,
        metadata={
            "used_when": (("controller", ("nmpc_velocity", "nmpc_position")), ("solver", ("rti",))),
            "range": "[1, 100]",
            "doc": "Gauss-Newton SQP steps per control step (a cold start runs 5)",
        },
    )
    nmpc_velocity: NmpcVelocityConfig = field(
        default=NmpcVelocityConfig(), metadata={"used_when": ("controller", ("nmpc_velocity",))}
    )
    nmpc_position: NmpcPositionConfig = field(
        default=NmpcPositionConfig(), metadata={"used_when": ("controller", ("nmpc_position",))}
    )
    bounded_mpc: BoundedMpcConfig = field(
        default=BoundedMpcConfig(), metadata={"used_when": ("controller", ("bounded_mpc",))}
    )
    stabilized_feedback: StabilizedFeedbackConfig = field(
        default=StabilizedFeedbackConfig(),
        metadata={"used_when": ("controller", ("stabilized_feedback",))},
    )
    flatness: FlatnessConfig = field(
        default=FlatnessConfig(), metadata={"used_when": ("controller", ("flatness",))}
    )
    go_to_goal: GoToGoalConfig = field(
        default=GoToGoalConfig(), metadata={"used_when": ("controller", ("go_to_goal",))}
    )
    faults: FaultInjection = FaultInjection()

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller {self.controller!r} not in {CONTROLLERS}")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver {self.solver!r} not in {SOLVERS}")
        if self.rti_qpsol not in RTI_QP_SOLVERS:
            raise ValueError(f"rti_qpsol {self.rti_qpsol!r} not in {RTI_QP_SOLVERS}")
        if self.rti_iterations < 1:
            raise ValueError("rti_iterations must be >= 1")
        if self.integrator not in ("euler", "rk4"):
            raise ValueError(f"integrator {self.integrator!r} not in ('euler', 'rk4')")
        if self.horizon < 1:
            raise ValueError("horizon must be >= 1")
        if not self.dt_s > 0.0:
            raise ValueError("dt_s must be > 0")
        if self.nmpc_velocity.heading not in HEADING_METHODS:
            raise ValueError(f"heading {self.nmpc_velocity.heading!r} not in {HEADING_METHODS}")
        if self.nmpc_velocity.gain_set not in GAIN_SETS:
            raise ValueError(f"gain_set {self.nmpc_velocity.gain_set!r} not in {tuple(GAIN_SETS)}")
        for sub in (self.nmpc_velocity, self.nmpc_position):
            if sub.jerk_scope not in ("applied", "plan"):
                raise ValueError(f"jerk_scope {sub.jerk_scope!r} not in ('applied', 'plan')")
        if self.nmpc_position.reference not in ("ramp", "next_pose"):
            raise ValueError("nmpc_position.reference must be 'ramp' or 'next_pose'")
        if self.bounded_mpc.modulate_at not in MODULATE_AT:
            raise ValueError(f"bounded_mpc.modulate_at must be one of {MODULATE_AT}")
        if not self.bounded_mpc.epsilon_m > 0.0:
            raise ValueError("bounded_mpc.epsilon_m must be > 0")
        if self.flatness.n_step < 1:
            raise ValueError("flatness.n_step must be >= 1")
