"""Soak test: many control steps in a dense crowd with every fault injector firing at random.

``run_soak(steps, seed, out_dir)`` runs the shipped ``fault_soak_dense_crowd`` scenario (its
duration set to ``steps`` control steps) through the normal runner with a monitoring episode
hook, and returns a report: steps run, wall time, RSS at the start / end (psutil),
exceptions that escaped the loop, non-finite or out-of-limit commands, the command status counts,
the faults injected and whether ``metrics.json`` is complete.  ``qolo soak`` prints it and writes
``soak.json`` beside the run's outputs; its exit code is 0 when the soak passed.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import time
import traceback
from pathlib import Path
from typing import Any, Dict, List, Optional

from experiments.episode import Hook

__all__ = ["SOAK_SCENARIO", "METRICS_KEYS", "run_soak", "run_soak_cli", "rss_mb"]

log = logging.getLogger(__name__)

SOAK_SCENARIO = "fault_soak_dense_crowd"

#: Top-level keys a complete metrics.json of a fault run has.
METRICS_KEYS = (
    "scenario", "seed", "sim_time_s", "steps", "success", "collisions", "collisions_pedestrians",
    "collisions_obstacles", "max_contact_force_n", "min_clearance_m", "discomfort_frequency",
    "target", "motion", "compute", "realtime_factor", "wall_time_s", "solver_failures",
    "command_status", "pipeline", "faults",
)

_RSS_EVERY = 250  # steps between RSS samples


def rss_mb() -> float:
    """Resident set size of this process in MiB (psutil, else /proc)."""
    try:
        import psutil

        return psutil.Process(os.getpid()).memory_info().rss / 2**20
    except ImportError:  # pragma: no cover - psutil is a dev dependency
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
        return float("nan")


class _Monitor(Hook):
    """Episode hook: checks every command against the robot's limits, samples RSS."""

    def __init__(self, limits: Any) -> None:
        self.steps = 0
        self.nonfinite = 0
        self.out_of_limits = 0
        self.status: Dict[str, int] = {}
        self.perception_status: Dict[str, int] = {}
        self.rss: List[tuple] = []
        self.limits = limits

    def on_decision(self, obs: Any, decision: Any) -> None:
        cmd, info = decision.command, decision.info
        v, w = float(cmd.v_mps), float(cmd.omega_radps)
        if not (math.isfinite(v) and math.isfinite(w)):
            self.nonfinite += 1
        elif not (
            self.limits.v_min_mps - 1e-9 <= v <= self.limits.v_max_mps + 1e-9
            and abs(w) <= self.limits.omega_max_radps + 1e-9
        ):
            self.out_of_limits += 1
        s = cmd.status.value
        self.status[s] = self.status.get(s, 0) + 1
        ps = str(info.get("perception_status", "n/a"))
        self.perception_status[ps] = self.perception_status.get(ps, 0) + 1
        if self.steps % _RSS_EVERY == 0:
            self.rss.append((self.steps, rss_mb()))
        self.steps += 1


def run_soak(steps: int = 10000, seed: int = 0, out_dir: Optional[Path] = None,
             progress: bool = False) -> Dict[str, Any]:
    """Run the soak and return its report (see the module docstring)."""
    from experiments.config import load_scenario, resolve_scenario
    from experiments.io import FolderBusyError
    from experiments.runner import run_episode
    from experiments.schema import ScenarioError
    from experiments.wiring import build_policy

    if steps < 1:
        raise ScenarioError(f"soak: --steps: expected an integer >= 1, got {steps}")
    if seed < 0:  # the key `seed`'s range: bad input, before anything is written
        raise ScenarioError(f"soak: --seed: expected an integer >= 0, got {seed}")
    base = load_scenario(resolve_scenario(SOAK_SCENARIO))
    dt = base.sim.physics.control_dt_s
    scenario = dataclasses.replace(base, duration_s=steps * dt)
    out_dir = Path(out_dir) if out_dir is not None else Path("runs") / "soak" / str(seed)
    rss_start = rss_mb()
    policy = build_policy(scenario, seed)
    monitor = _Monitor(policy.stack.config.control.limits)
    t0 = time.perf_counter()
    exceptions: List[str] = []
    metrics: Dict[str, Any] = {}
    try:
        res = run_episode(scenario, seed=seed, out_dir=out_dir, video=False, rerun=False,
                          progress=progress, policy=policy, hooks=[monitor])
        metrics = res.metrics
    except (ScenarioError, FolderBusyError):
        raise  # bad input or a folder another process writes: exit 2, no report
    except Exception as exc:  # noqa: BLE001 - the soak reports whatever escaped the loop
        exceptions.append(f"{type(exc).__name__}: {exc}")
        log.error("soak: exception escaped the loop:\n%s", traceback.format_exc())
    wall = time.perf_counter() - t0
    rss_end = rss_mb()
    metrics_file = out_dir / "metrics.json"
    missing: List[str] = list(METRICS_KEYS)
    if metrics_file.is_file():
        on_disk = json.loads(metrics_file.read_text(encoding="utf-8"))
        missing = [k for k in METRICS_KEYS if k not in on_disk]
        if on_disk.get("steps") != monitor.steps:
            missing.append("steps (mismatch)")
    samples = monitor.rss
    # Growth over the second half of the run (after warm-up: solver caches, crowd arrays).
    half = [r for s, r in samples if s >= monitor.steps // 2]
    growth_2nd_half = (half[-1] - half[0]) if len(half) >= 2 else 0.0
    faults = metrics.get("faults", {})
    report = {
        "scenario": SOAK_SCENARIO,
        "seed": seed,
        "steps_requested": steps,
        "steps": monitor.steps,
        "wall_time_s": round(wall, 2),
        "rss_start_mb": round(rss_start, 1),
        "rss_first_step_mb": round(samples[0][1], 1) if samples else None,
        "rss_end_mb": round(rss_end, 1),
        "rss_growth_second_half_mb": round(growth_2nd_half, 1),
        "rss_samples_mb": [(s, round(r, 1)) for s, r in samples],
        "exceptions": exceptions,
        "nan_commands": monitor.nonfinite,
        "out_of_limit_commands": monitor.out_of_limits,
        "command_status": monitor.status,
        "perception_status": monitor.perception_status,
        "faults_injected_steps": faults.get("injected_steps", {}),
        "fault_command_status": faults.get("command_status", {}),
        "stack_fault_counts": faults.get("stack_fault_counts", {}),
        "collisions": metrics.get("collisions"),
        "metrics_file": str(metrics_file),
        "metrics_missing_keys": missing,
    }
    report["passed"] = bool(
        not exceptions and monitor.nonfinite == 0 and monitor.out_of_limits == 0
        and monitor.steps == steps and not missing
        and growth_2nd_half < max(50.0, 0.25 * (samples[0][1] if samples else 100.0))
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    from experiments.io import atomic_write_json

    atomic_write_json(out_dir / "soak.json", report)
    return report


def _print_report(rep: Dict[str, Any]) -> None:
    """The CLI output function."""
    lines = [
        f"soak               {rep['scenario']} (seed {rep['seed']}): "
        f"{'PASSED' if rep['passed'] else 'FAILED'}",
        f"steps              {rep['steps']} / {rep['steps_requested']} in {rep['wall_time_s']:.1f} s wall",
        f"RSS                start {rep['rss_start_mb']:.1f} MiB, first step "
        f"{rep['rss_first_step_mb']} MiB, end {rep['rss_end_mb']:.1f} MiB "
        f"(second-half growth {rep['rss_growth_second_half_mb']:.1f} MiB)",
        f"exceptions         {len(rep['exceptions'])} {'; '.join(rep['exceptions'])}".rstrip(),
        f"NaN commands       {rep['nan_commands']} (out of limits {rep['out_of_limit_commands']})",
        f"command status     {rep['command_status']}",
        f"faults injected    {rep['faults_injected_steps']}",
        f"stack fault counts {rep['stack_fault_counts']}",
        f"metrics.json       {rep['metrics_file']} "
        f"({'complete' if not rep['metrics_missing_keys'] else 'missing ' + ', '.join(rep['metrics_missing_keys'])})",
    ]
    for line in lines:
        print(line)


def run_soak_cli(args: Any) -> int:
    out = Path(args.out) / "soak" / str(args.seed) if getattr(args, "out", None) else None
    rep = run_soak(int(args.steps), int(args.seed), out, progress=False)
    _print_report(rep)
    return 0 if rep["passed"] else 1
