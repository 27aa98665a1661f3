"""Low-level control (thesis ch. 6): from desired velocity to unicycle commands.

Public API: :class:`ControlConfig` (+ sub-configs), :class:`Controller`, :func:`make_controller`,
:func:`grid_search`.  Plots live in :mod:`experiments.tooling.control_figures` (imports matplotlib lazily);
benchmark cases in :mod:`experiments.tooling.control_cases`; an ideal unicycle in
:mod:`pipeline.control.unicycle` and a closed-loop helper in :mod:`pipeline.control.closed_loop`.

Controllers (``ControlConfig.controller``):

* ``nmpc_velocity`` (default, §6.5): tracks ``plan.xi_dot`` and a heading reference
  (Eq. 6.49 / 6.50 / sigmoid 6.51–6.53), fatrop, N = 20, RK4;
* ``nmpc_position`` (§6.4): tracks the DS integrated along the horizon (p + (k+1)·dt·ξ̇,
  θ = atan2 ξ̇; ``reference="next_pose"`` is the thesis's single next pose);
* ``bounded_mpc`` (§6.6): feedback linearisation of P at ε, bounded by a linear MPC in osqp;
* ``stabilized_feedback`` (§6.2): Eq. 6.18 towards ξ + lookahead·ξ̇;
* ``flatness`` (§6.1): cubic flat path towards ξ + n_step·dt·ξ̇.

Every controller runs inside :class:`~pipeline.control.guard.GuardedController`: commands are
clipped to Table 6.1 speed limits and to the acceleration limits relative to the previous issued
command; failures, NaN, exceptions and overruns give the shifted previous plan (FALLBACK) or a
bounded brake (BRAKE) with ``Command.message`` saying why.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pipeline.control.config import (
    GAIN_SETS,
    BoundedMpcConfig,
    ControlConfig,
    FaultInjection,
    FlatnessConfig,
    NmpcPositionConfig,
    NmpcVelocityConfig,
    StabilizedFeedbackConfig,
    VelocityGains,
)

if TYPE_CHECKING:
    from pipeline.control.factory import Controller, make_controller
    from pipeline.control.stabilized_feedback import grid_search

#: Names resolved on first use (PEP 562): a configuration needs only the configs above; the
#: controllers' modules are imported by whoever builds or searches one.
_LAZY = {
    "Controller": "pipeline.control.factory",
    "make_controller": "pipeline.control.factory",
    "grid_search": "pipeline.control.stabilized_feedback",
}

__all__ = [
    "ControlConfig",
    "NmpcVelocityConfig",
    "NmpcPositionConfig",
    "BoundedMpcConfig",
    "StabilizedFeedbackConfig",
    "FlatnessConfig",
    "FaultInjection",
    "VelocityGains",
    "GAIN_SETS",
    "Controller",
    "make_controller",
    "grid_search",
]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(_LAZY[name]), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
