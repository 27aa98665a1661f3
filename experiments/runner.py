"""Episode runner: physics ≈500 Hz, crowd 20 Hz (bodies at 100 Hz), pipeline 20 Hz, headless (DESIGN §5).

``run_episode(scenario, seed, out_dir, video=False, rerun=True)`` builds the world, runs the
policy (the pipeline stack) in closed loop, and writes into ``out_dir``: ``metrics.json``, ``config.toml`` (the complete resolved configuration:
``qolo run out_dir/config.toml`` reproduces the run), ``trajectory.npz``, ``recording.rrd`` (when ``rerun``) and ``video.mp4`` (when ``video``).
Files are written to a temporary name and renamed, so a crashed run leaves no half-written file.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Optional

import numpy as np

from experiments.config import ScenarioConfig, to_toml
from experiments.metrics import MetricsRecorder
from experiments.video import frame_state
from experiments.wiring import GroundTruthView, build_detector, build_policy
from pipeline.types import PeopleDetections
from sim.world import World

__all__ = ["run_episode", "EpisodeResult", "atomic_write_text"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EpisodeResult:
    out_dir: Path
    metrics: Dict[str, Any]
    video: Optional[Path]
    recording: Optional[Path]
    video_error: Optional[str] = None


def atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _progress(total: int, enabled: bool, desc: str):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="step", leave=False, mininterval=0.5)


def run_episode(
    scenario: ScenarioConfig,
    seed: Optional[int] = None,
    out_dir: Optional[Path] = None,
    video: bool = False,
    rerun: bool = True,
    progress: bool = False,
    policy: Any = None,
) -> EpisodeResult:
    """Run one seeded episode of ``scenario`` and write its outputs into ``out_dir``."""
    seed = scenario.seed if seed is None else int(seed)
    out_dir = Path(out_dir) if out_dir is not None else Path("runs") / scenario.name / str(seed)
    rng = np.random.default_rng(seed)
    world = World(scenario.world_spec(), rng)
    detector = build_detector(scenario, np.random.default_rng([seed, 1]))
    policy = policy if policy is not None else build_policy(scenario, seed)
    dt = scenario.sim.physics.control_dt_s
    n_steps = int(round(scenario.duration_s / dt))
    goal = np.asarray(scenario.goal.position, float) if scenario.goal else None
    metrics = MetricsRecorder(
        config=scenario.metrics, dt_s=dt, goal=goal,
        goal_tolerance_m=scenario.goal.tolerance_m if scenario.goal else 0.3,
        deadline_ms=scenario.pipeline.deadline_ms,
    )
    evaluator = getattr(policy, "make_evaluator", lambda: None)()
    injector = None
    if scenario.faults:
        from experiments.faults import build_fault_injector  # fault injection (robustness)

        injector = build_fault_injector(scenario, np.random.default_rng([seed, 2]), policy)

    out_dir.mkdir(parents=True, exist_ok=True)  # everything above validated: now write
    recorder = None
    rrd_path = out_dir / "recording.rrd"
    if rerun:
        from experiments.recording import Recorder

        tmp_rrd = out_dir / ".recording.rrd.tmp"
        recorder = Recorder(tmp_rrd, scenario.name, f"{scenario.name}-{seed}")
        recorder.log_scene(world.spec.obstacles)
        if hasattr(policy, "log_field"):
            policy.log_field = True

    composer, video_error = None, None
    if video:
        from experiments.video import open_video

        composer, video_error = open_video(world.model, scenario.render, out_dir / "video.mp4", dt,
                                           world.spec.obstacles)
        if composer is not None and hasattr(policy, "log_field"):
            policy.log_field = True  # the map draws the DS field

    traj = {k: [] for k in ("t", "pose", "pose_estimate", "twist", "command", "peds", "target_estimate",
                            "timings_ms", "heading_reference")}
    circles = []  # the enlarged obstacle circles the planner saw, one (K, 3) array a step
    bar = _progress(n_steps, progress, scenario.name)
    wall0 = time.perf_counter()
    reached_at = None
    for k in range(n_steps):
        truth = world.robot_truth()
        est = world.robot_estimate(truth)
        t_s = truth.t_s
        scans = world.scans(est)
        peds = world.pedestrians()
        people = (
            detector.step(t_s, truth.pose, peds.positions, peds.active)
            if detector is not None
            else PeopleDetections.empty(t_s)
        )
        gt = GroundTruthView(peds=peds, robot=truth, obstacles=world.spec.obstacles)
        if injector is not None:
            scans, people, est = injector.apply(k, t_s, scans, people, est)
        t0 = time.perf_counter()
        cmd, info = policy.step(scans, est, people, t_s, ground_truth=gt)
        step_ms = (time.perf_counter() - t0) * 1e3
        world.set_command(cmd.v_mps, cmd.omega_radps)
        contacts = world.contacts()
        tv = peds.velocities[peds.target_index] if peds.target_index >= 0 else None
        timings = dict(info.get("timings_ms", {}))
        timings["step"] = step_ms
        metrics.record(
            t_s, truth.pose, (cmd.v_mps, cmd.omega_radps), cmd.status.value,
            peds.positions, peds.radii, peds.active, peds.target_index, tv,
            contacts.pedestrians, contacts.obstacles, contacts.max_force_n,
            world.obstacle_clearance() if world.spec.obstacles else np.inf,
            timings, info.get("target_visible"),
        )
        if evaluator is not None:
            evaluator(info, gt)
        traj["t"].append(t_s)
        traj["pose"].append(truth.pose)
        traj["pose_estimate"].append(est.pose)
        traj["twist"].append(truth.twist)
        traj["command"].append((cmd.v_mps, cmd.omega_radps))
        traj["peds"].append(peds.positions)
        traj["timings_ms"].append([timings.get(k, np.nan) for k in ("perception", "planning", "control", "step")])
        te = info.get("target_position")
        traj["target_estimate"].append(te if te is not None else (np.nan, np.nan))
        traj["heading_reference"].append(info.get("heading_reference", np.nan))
        circles.append(info.get("obstacle_circles"))
        if recorder is not None or composer is not None:
            shown = frame_state(t_s, truth.pose, cmd, info, peds, metrics, goal)
            if recorder is not None:
                recorder.log_step(shown, timings)
            if composer is not None:
                composer.step(world.data, shown)
        world.advance()
        if bar is not None:
            bar.update(1)
        if metrics.goal_reached and reached_at is None:
            reached_at = k
            break
    wall = time.perf_counter() - wall0
    if bar is not None:
        bar.close()
    sim_time = len(metrics.t) * dt
    summary = metrics.summary(scenario.name, seed, sim_time / max(wall, 1e-9), wall)
    if evaluator is not None and hasattr(evaluator, "summary"):
        summary["detection"] = evaluator.summary()
    summary["min_clearance_by_class_m"] = metrics.clearance_by_class(world.pedestrian_classes)
    summary["pedestrian_path_efficiency"] = _path_efficiency(traj["peds"], world.n_peds)
    summary["pipeline"] = getattr(policy, "describe", lambda: {})()
    if injector is not None:
        summary["faults"] = injector.summary()

    video_path = None
    if composer is not None:
        video_path = composer.close()
        summary["video"] = composer.summary()
    if recorder is not None:
        recorder.close()
        os.replace(out_dir / ".recording.rrd.tmp", rrd_path)
    tmp_npz = out_dir / ".trajectory.tmp.npz"
    np.savez_compressed(
        tmp_npz,
        **{k: np.asarray(v, dtype=float) for k, v in traj.items()},
        ped_radii=world.radii, target_index=np.array(world.target_index),
        obstacle_circles=_padded(circles),
    )
    os.replace(tmp_npz, out_dir / "trajectory.npz")
    resolved = dataclasses.replace(scenario, seed=seed)
    atomic_write_text(out_dir / "config.toml", to_toml(
        resolved, f"{scenario.name}, seed {seed}: the complete resolved configuration of this run\n"
                  f"(from {scenario.source}); `qolo run {out_dir / 'config.toml'}` reproduces it"))
    atomic_write_text(out_dir / "metrics.json", json.dumps(summary, indent=2, sort_keys=True))
    return EpisodeResult(out_dir, summary, video_path, rrd_path if rerun else None, video_error)


def _padded(per_step: list) -> np.ndarray:
    """(T, K, 3) array of per-step (x, y, r) circles, NaN-padded to the most seen in a step."""
    rows = [np.zeros((0, 3)) if c is None else np.asarray(c, float).reshape(-1, 3) for c in per_step]
    out = np.full((len(rows), max((len(r) for r in rows), default=0), 3), np.nan)
    for k, r in enumerate(rows):
        out[k, :len(r)] = r
    return out


def _path_efficiency(peds_per_step: list, n_peds: int) -> Dict[str, Any]:
    """The pedestrians' own straight-line / travelled distance (tracks of ≥ 0.5 m;
    sim.crowd.metrics.path_efficiency)."""
    from sim.crowd.metrics import path_efficiency

    peds = np.asarray(peds_per_step, dtype=float).reshape(len(peds_per_step), n_peds, 2)
    eff = path_efficiency(peds) if n_peds and len(peds) > 1 else np.zeros(0)
    eff = eff[np.isfinite(eff)]
    return {
        "mean": float(eff.mean()) if eff.size else None,
        "min": float(eff.min()) if eff.size else None,
        "tracks": int(eff.size),
    }
