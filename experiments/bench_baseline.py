"""The thesis configuration ``qolo bench`` compares against: K-means + linear-weight filter, the
loop modulation (``pipeline.planning.baseline.ThesisPlanner``), IPOPT cold N = 15.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Optional

import numpy as np

from pipeline.planning.baseline import ThesisPlanner

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------------------- thesis stack
def thesis_stack_config(ours, perception: str = "kmeans"):
    """The thesis configuration of a ``StackConfig``: K-means (or ``perception``, e.g. "gmm_lof") +
    linear-weight filter, IPOPT cold N = 15 (the loop modulation is put in by :func:`make_stack`)."""
    per = dataclasses.replace(ours.perception, method=perception, velocity_filter="linear_weight")
    ctl = dataclasses.replace(ours.control, controller="nmpc_velocity", horizon=15, solver="ipopt",
                              warm_start=False, max_iter=3000, deadline_ms=1e9)
    return dataclasses.replace(ours, perception=per, control=ctl, deadline_ms=1e9)


def make_stack(scenario, seed: int, thesis: bool = False, thesis_perception: str = "kmeans",
               solver: Optional[str] = None):
    """The scenario's stack (``thesis=False``) or its thesis-equivalent configuration;
    ``solver`` replaces the nMPC's solver of the scenario's stack."""
    from experiments.wiring import build_policy
    from pipeline.stack import Stack

    cfg = build_policy(scenario, seed).stack.config
    if solver is not None:
        cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, solver=solver))
    goal = np.asarray(scenario.goal.position, float) if scenario.goal else None
    if not thesis:
        return Stack(cfg, seed=seed, goal_xy=goal)
    stack = Stack(thesis_stack_config(cfg, thesis_perception), seed=seed, goal_xy=goal)
    stack.planner = ThesisPlanner(stack.config.planning)
    return stack
