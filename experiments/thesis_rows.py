"""The MuJoCo rows of ``docs/thesis.md`` measured: ``python -m experiments.thesis_rows [NAME ...]``
runs each row's scenario (with the row's ``--set`` overrides and seeds, the wall-clock deadline
lifted as the regression tests do) and prints one ``row seed quantity value`` line per number
the row quotes.

The ideal-unicycle rows (§6.1.1, §6.2.1) are :mod:`experiments.thesis_checks`'s.
"""

from __future__ import annotations

import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterator, Mapping, Optional, Sequence, Tuple

import numpy as np

__all__ = ["LITERAL_ROWS", "ROWS", "Row", "row_numbers", "run_rows"]

#: commanded v below this counts as driving backwards (docs/thesis.md: "backwards")
BACKWARDS_MPS = -0.05


@dataclass(frozen=True)
class Row:
    """One row: a shipped scenario, its overrides (dotted keys as ``qolo run --set``), seeds."""

    scenario: str
    overrides: Tuple[Tuple[str, Any], ...] = ()
    seeds: Tuple[int, ...] = (0,)


_HEADING = "pipeline.control.nmpc_velocity.heading"
_N = "pipeline.control.horizon"
_BOUNDED = (("pipeline.control.controller", "bounded_mpc"),)
_AT_P = (("pipeline.control.bounded_mpc.modulate_at", "look_ahead"),)
_STATIC = "pipeline.planning.use_obstacle_velocities"

ROWS: Dict[str, Row] = {
    "6.4.1_test1": Row("thesis_ch6_limits_test1"),
    "6.4.1_test2": Row("thesis_ch6_limits_test2"),
    "6.4.1_test2_next_pose": Row("thesis_ch6_limits_test2",
                                 (("pipeline.control.nmpc_position.reference", "next_pose"),)),
    "6.4.1_test3": Row("thesis_ch6_limits_test3"),
    "6.4.1_test3_plan": Row("thesis_ch6_limits_test3",
                            (("pipeline.control.nmpc_position.jerk_scope", "plan"),)),
    **{f"6.4_position_moving_target_n{n}{tag}": Row("thesis_ch6_moving_target", (
        ("pipeline.control.controller", "nmpc_position"), (_N, n),
        ("pipeline.control.nmpc_position.travel_direction", on)))
       for n in (7, 10, 15, 20, 30) for tag, on in (("", False), ("_direction", True))},
    "6.5.1_test1": Row("thesis_ch6_static_ellipses"),
    "6.5.1_test1_eq_6_63": Row("thesis_ch6_static_ellipses",
                               (("pipeline.control.nmpc_velocity.gain_set", "eq_6_63"),)),
    "6.5.1_test1_jerk": Row("thesis_ch6_static_ellipses",
                            (("pipeline.control.nmpc_velocity.jerk_limits", True),)),
    "6.5.1_test1_jerk_applied": Row("thesis_ch6_static_ellipses", (
        ("pipeline.control.nmpc_velocity.jerk_limits", True),
        ("pipeline.control.nmpc_velocity.jerk_scope", "applied"))),
    "6.5.1_test2": Row("thesis_ch6_moving_target"),
    "6.5.1_test3": Row("thesis_ch6_moving_target", ((_HEADING, "sigmoid"),)),
    "6.5.1_test4": Row("thesis_ch6_moving_target_n15", ((_HEADING, "sigmoid"),)),
    "6.5.1_test4_target": Row("thesis_ch6_moving_target_n15"),
    "6.5.1_test4_thesis_cost": Row("thesis_ch6_moving_target_n15", (
        (_HEADING, "sigmoid"), ("pipeline.control.nmpc_velocity.travel_direction", False))),
    "6.6.1_test1": Row("thesis_ch6_static_ellipses", _BOUNDED + ((_N, 20),)),
    "6.6.1_test2": Row("thesis_ch6_moving_target", _BOUNDED + ((_N, 20),)),
    "6.6.1_test3": Row("thesis_ch6_moving_target", _BOUNDED + ((_N, 10),)),
    "6.6.1_test4_eps0.05": Row("thesis_ch6_moving_target", _BOUNDED + (
        (_N, 10), ("pipeline.control.bounded_mpc.epsilon_m", 0.05))),
    "6.6.1_test4_eps0.1": Row("thesis_ch6_moving_target", _BOUNDED + (
        (_N, 10), ("pipeline.control.bounded_mpc.epsilon_m", 0.1))),
    "6.6.1_test2_look_ahead": Row("thesis_ch6_moving_target", _BOUNDED + _AT_P + ((_N, 20),)),
    "6.6.1_test3_look_ahead": Row("thesis_ch6_moving_target", _BOUNDED + _AT_P + ((_N, 10),)),
    "6.6.1_test4_eps0.05_look_ahead": Row("thesis_ch6_moving_target", _BOUNDED + _AT_P + (
        (_N, 10), ("pipeline.control.bounded_mpc.epsilon_m", 0.05))),
    "6.6.1_test4_eps0.1_look_ahead": Row("thesis_ch6_moving_target", _BOUNDED + _AT_P + (
        (_N, 10), ("pipeline.control.bounded_mpc.epsilon_m", 0.1))),
    "8.1_test1": Row("thesis_ch8_sim_target_test1", seeds=(0, 1, 2)),
    "8.1_test1_static_walkers": Row("thesis_ch8_sim_target_test1", ((_STATIC, False),), (0, 1, 2)),
    "8.1_test1_static_walkers_thesis_cost": Row("thesis_ch8_sim_target_test1", (
        (_STATIC, False), ("pipeline.control.nmpc_velocity.travel_direction", False)), (0, 1, 2)),
    "8.1_test1_thesis_cost": Row("thesis_ch8_sim_target_test1", (
        ("pipeline.control.nmpc_velocity.travel_direction", False),), (0, 1, 2)),
    "8.1_test2": Row("thesis_ch8_sim_target_test2", seeds=(0, 1, 2)),
    "8.1_test3": Row("thesis_ch8_sim_target_test3", seeds=(0, 1, 2)),
    "8.1_test3_static_walkers": Row("thesis_ch8_sim_target_test3", ((_STATIC, False),), (0, 1, 2)),
    "8.1_test4": Row("thesis_ch8_sim_target_test4", seeds=(0, 1, 2)),
    "8.1_test5": Row("thesis_ch8_sim_target_test5", seeds=(0, 1, 2)),
    "8.2_test1": Row("thesis_ch8_detected_target_test1"),
    "8.2_test2": Row("thesis_ch8_detected_target_test2"),
    "demo": Row("demo_crowd_follow", seeds=(0, 1, 2)),
}

#: The rows measured again with the thesis's algorithm as written (``variant = "thesis"``,
#: :data:`experiments.config.THESIS_VARIANT`): ``<row>_literal``, the row's overrides kept.
LITERAL_ROWS = ("6.4.1_test1", "6.4.1_test2", "6.4.1_test3", "6.5.1_test1",
                "6.5.1_test1_eq_6_63", "6.5.1_test1_jerk", "6.5.1_test1_jerk_applied",
                "6.5.1_test2", "6.5.1_test3", "6.5.1_test4", "6.6.1_test1", "6.6.1_test2",
                "6.6.1_test3", "6.6.1_test4_eps0.05", "6.6.1_test4_eps0.1", "8.1_test1",
                "8.1_test2", "8.1_test3", "8.1_test4", "8.1_test5", "8.2_test1", "8.2_test2",
                "demo")
ROWS.update({f"{name}_literal": Row(ROWS[name].scenario,
                                    ROWS[name].overrides + (("variant", "thesis"),),
                                    ROWS[name].seeds)
             for name in LITERAL_ROWS})


def row_numbers(metrics: Mapping[str, Any], traj: Mapping[str, np.ndarray]) -> Dict[str, float]:
    """The quantities the rows quote, from one run's ``metrics.json`` and ``trajectory.npz``."""
    from experiments.thesis_figures import inside_walker_circle

    v = np.asarray(traj["command"])[:, 0]
    pose = np.asarray(traj["pose"])
    out: Dict[str, float] = {
        "collisions": float(metrics["collisions"]),
        "min_clearance_m": float(metrics["min_clearance_m"]),
        "backwards_share": float(np.mean(v < BACKWARDS_MPS)),
        "min_v_mps": float(v.min()),
        "path_m": float(np.sum(np.linalg.norm(np.diff(pose[:, :2], axis=0), axis=1))),
        "max_accel_mps2": float(metrics["motion"]["max_accel"]),
        "max_jerk_mps3": float(metrics["motion"]["max_jerk"]),
        "distance_cost": float(metrics["motion"]["distance_cost"]),
        "solver_failures": float(metrics["solver_failures"]),
    }
    target = metrics.get("target") or {}
    if target.get("mean_error_m") is not None:
        out["mean_error_m"] = float(target["mean_error_m"])
        out["p95_error_m"] = float(target["p95_error_m"])
    goal = metrics.get("goal") or {}
    if goal:
        out["goal_reached"] = float(bool(goal.get("reached")))
        if goal.get("reached"):
            out["time_to_goal_s"] = float(goal["time_to_goal_s"])
    if "obstacle_circles" in traj and int(traj["target_index"]) >= 0:
        inside = inside_walker_circle(traj)
        out["entry_steps"] = float(inside.sum())
        if inside.any():
            out["entry_from_s"] = float(np.asarray(traj["t"])[int(np.argmax(inside))])
    return out


def run_rows(names: Optional[Sequence[str]] = None) -> Iterator[Tuple[str, int, str, float]]:
    """(row, seed, quantity, value) of the selected rows (all by default; a name selects the
    rows that contain it), run by run."""
    from experiments.config import load_scenario, resolve_scenario
    from experiments.runner import run_episode

    for name, row in ROWS.items():
        if names and not any(n in name for n in names):
            continue
        overrides = list(row.overrides) + [("pipeline.deadline_ms", 1.0e4)]
        scenario = load_scenario(resolve_scenario(row.scenario), overrides)
        for seed in row.seeds:
            with tempfile.TemporaryDirectory() as tmp:
                res = run_episode(scenario, seed, Path(tmp), rerun=False)
                traj = dict(np.load(res.out_dir / "trajectory.npz"))
            for key, val in row_numbers(res.metrics, traj).items():
                yield name, seed, key, val


def main(argv: Optional[Sequence[str]] = None) -> int:
    for name, seed, key, val in run_rows(list(argv if argv is not None else sys.argv[1:])):
        sys.stdout.write(f"{name}  seed {seed}  {key}  {val:.4g}\n")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
