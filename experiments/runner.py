"""Episode runner: one seeded episode of a scenario, headless, and its output files.

``run_episode(scenario, seed, out_dir, video=False, rerun=True)`` steps an
``experiments.episode.Episode`` (physics ≈500 Hz, crowd 20 Hz with bodies at 100 Hz, pipeline
20 Hz) to the end and writes into ``out_dir``: ``metrics.json``, ``config.toml`` (the complete
resolved configuration: ``qolo run out_dir/config.toml`` reproduces the run), ``trajectory.npz``,
``recording.rrd`` (when ``rerun``) and ``video.mp4`` (when ``video``).  The trajectory, the
recording and the video are episode hooks.  The folder is built in a scratch sibling under the
folder's lock and replaced as a whole when the run is complete (``experiments.io.atomic_dir``):
it always holds one complete run (never a mix of two, never a file left from an earlier one), and
a concurrent writer of the same folder is refused (``experiments.io.FolderBusyError``).  The
``figures/`` that ``qolo figures`` made in the folder are drawn again from the new run.

``run_folder`` names a run's folder: ``<root>/<scenario>/<seed>`` for the scenario as shipped,
``<root>/<scenario>/<seed>-<8 hex>`` when overrides change it (the hash of the effective
override set), so a run never replaces a run of another configuration.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from experiments.config import ScenarioConfig, list_scenarios, load_scenario, to_toml
from experiments.episode import Episode, Hook, StepRecord
from experiments.io import atomic_dir, atomic_savez, atomic_write_json, atomic_write_text
from experiments.schema import ScenarioError, to_table
from experiments.video import frame_state

__all__ = ["run_episode", "EpisodeResult", "TrajectoryHook", "run_folder", "override_set",
           "FIGURES_DIR"]

FIGURES_DIR = "figures"  # what `qolo figures RUN` writes into a run folder
_TAG = re.compile(r"[0-9a-f]{8}")

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EpisodeResult:
    out_dir: Path
    metrics: Dict[str, Any]
    video: Optional[Path]
    recording: Optional[Path]
    video_error: Optional[str] = None


class TrajectoryHook(Hook):
    """Collects ``trajectory.npz``'s per-step arrays."""

    KEYS = ("t", "pose", "pose_estimate", "twist", "command", "peds", "ped_velocities",
            "target_estimate", "timings_ms", "heading_reference")

    def __init__(self) -> None:
        self.traj: Dict[str, List[Any]] = {k: [] for k in self.KEYS}
        self.circles: List[Any] = []  # the enlarged obstacle circles the planner saw, (K, 3) a step

    def on_step(self, record: StepRecord) -> None:
        obs, cmd, info = record.obs, record.decision.command, record.decision.info
        tr, timings = self.traj, record.decision.timings_ms
        tr["t"].append(obs.t_s)
        tr["pose"].append(obs.truth.pose)
        tr["pose_estimate"].append(obs.estimate.pose)
        tr["twist"].append(obs.truth.twist)
        tr["command"].append((cmd.v_mps, cmd.omega_radps))
        tr["peds"].append(obs.peds.positions)
        tr["ped_velocities"].append(obs.peds.velocities)  # what the metrics measured with
        tr["timings_ms"].append([timings.get(k, np.nan) for k in ("perception", "planning", "control", "step")])
        te = info.get("target_position")
        tr["target_estimate"].append(te if te is not None else (np.nan, np.nan))
        tr["heading_reference"].append(info.get("heading_reference", np.nan))
        self.circles.append(info.get("obstacle_circles"))


class _FrameHook(Hook):
    """The shown state of every step (``experiments.video.frame_state``) to the rerun recording
    and the video composer, after the step's metrics are recorded."""

    def __init__(self, episode: Episode, recorder: Any, composer: Any) -> None:
        self.episode, self.recorder, self.composer = episode, recorder, composer

    def on_step(self, record: StepRecord) -> None:
        ep, obs, dec = self.episode, record.obs, record.decision
        shown = frame_state(obs.t_s, obs.truth.pose, dec.command, dec.info, obs.peds, ep.metrics,
                            ep.goal)
        if self.recorder is not None:
            self.recorder.log_step(shown, dec.timings_ms)
        if self.composer is not None:
            self.composer.step(ep.world.data, shown)


def _flat(table: Dict[str, Any], prefix: str = "") -> Dict[str, Any]:
    out: Dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _run_config_tag(scenario: ScenarioConfig) -> Optional[str]:
    """When ``scenario`` was read from a run folder's ``config.toml`` (``<name>/<leaf>/config.toml``),
    that folder's override tag ("" for a plain ``<seed>`` folder); None otherwise."""
    src = Path(scenario.source)
    if src.name != "config.toml" or src.parent.parent.name != scenario.name:
        return None
    seed, _, tag = src.parent.name.partition("-")
    return tag if seed.isdigit() and (not tag or _TAG.fullmatch(tag)) else None


def override_set(scenario: ScenarioConfig, base: Optional[ScenarioConfig] = None) -> Dict[str, Any]:
    """The dotted keys whose resolved values differ between ``scenario`` and ``base`` (the seed
    aside), with ``scenario``'s values.  ``base`` defaults to the shipped scenario of the same
    name or, when none is shipped, to ``scenario``'s source file as written."""
    if base is None:
        shipped = list_scenarios().get(scenario.name)
        try:
            base = load_scenario(shipped if shipped is not None else Path(scenario.source))
        except (ScenarioError, OSError):
            return {}  # built in memory: nothing to compare with
    a = _flat(to_table(dataclasses.replace(base, seed=0)))
    b = _flat(to_table(dataclasses.replace(scenario, seed=0)))
    return {k: b.get(k) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)}


def run_folder(root: Path, scenario: ScenarioConfig) -> Path:
    """``root/<name>/<seed>`` for the scenario as written, ``root/<name>/<seed>-<tag>`` when
    overrides change it; ``tag`` is the first 8 hex digits of the SHA-256 of the override set
    (``override_set``, against the shipped scenario of that name when there is one).  A run
    replayed from a run folder's ``config.toml`` of an unshipped scenario keeps that folder's tag
    (its file already has the overrides in), so it never lands in the plain run's folder."""
    shipped = scenario.name in list_scenarios()
    inherited = None if shipped else _run_config_tag(scenario)
    diff = override_set(scenario)
    leaf = str(scenario.seed)
    if diff or inherited:
        doc = json.dumps([inherited or "", diff] if inherited else diff, sort_keys=True,
                         separators=(",", ":"), default=str)
        tag = hashlib.sha256(doc.encode("utf-8")).hexdigest()[:8] if diff else inherited
        leaf += f"-{tag}"
    return Path(root) / scenario.name / leaf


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
    hooks: Sequence[Hook] = (),
) -> EpisodeResult:
    """Run one seeded episode of ``scenario`` and write its outputs into ``out_dir``.

    ``policy``: an ``experiments.episode.Policy`` (default: the scenario's pipeline stack);
    ``hooks``: extra ``experiments.episode.Hook`` s, called after the fault injector.
    """
    seed = scenario.seed if seed is None else int(seed)
    out_dir = Path(out_dir) if out_dir is not None else Path("runs") / scenario.name / str(seed)
    trajectory = TrajectoryHook()
    ep = Episode(scenario, seed, policy, hooks=[trajectory, *hooks])
    ep.reset()  # everything validated (faults included): now write
    with atomic_dir(out_dir) as scratch:  # locked; the folder is replaced as a whole at the end
        summary, video_name, video_error = _write_run(ep, scenario, seed, scratch, out_dir,
                                                      trajectory, video, rerun, progress)
        if (out_dir / FIGURES_DIR).is_dir():  # figures of the run this one replaces: redrawn
            _redraw_figures(scratch)
    return EpisodeResult(out_dir, summary, out_dir / video_name if video_name else None,
                         out_dir / "recording.rrd" if rerun else None, video_error)


def _write_run(ep: Episode, scenario: ScenarioConfig, seed: int, scratch: Path, out_dir: Path,
               trajectory: TrajectoryHook, video: bool, rerun: bool,
               progress: bool) -> Tuple[Dict[str, Any], Optional[str], Optional[str]]:
    """Run ``ep`` writing every output into ``scratch`` (renamed to ``out_dir`` by the caller);
    returns the summary, the video's file name (None when not written) and why not."""
    world = ep.world
    recorder = None
    if rerun:
        from experiments.recording import Recorder

        recorder = Recorder(scratch / ".recording.rrd.tmp", scenario.name, f"{scenario.name}-{seed}",
                            start_pose=scenario.robot.start)
        recorder.log_scene(world.spec.obstacles)
    composer, video_error = None, None
    if video:
        from experiments.video import open_video

        composer, video_error = open_video(world.model, scenario.render, scratch / "video.mp4",
                                           ep.dt_s, world.spec.obstacles)
    if recorder is not None or composer is not None:
        ep.with_field = True  # the recording and the video's map draw the DS field
        ep.hooks.append(_FrameHook(ep, recorder, composer))

    bar = _progress(ep.n_steps, progress, scenario.name)
    ep.run(bar)
    if bar is not None:
        bar.close()
    summary = ep.summary()

    video_name = None
    if composer is not None:
        written = composer.close()
        video_name = Path(written).name if written is not None else None
        summary["video"] = composer.summary()
    if recorder is not None:
        recorder.close()
        os.replace(scratch / ".recording.rrd.tmp", scratch / "recording.rrd")  # rerun writes it
    atomic_savez(
        scratch / "trajectory.npz",
        **{k: np.asarray(v, dtype=float) for k, v in trajectory.traj.items()},
        ped_radii=world.radii, target_index=np.array(world.target_index),
        obstacle_circles=_padded(trajectory.circles),
    )
    resolved = dataclasses.replace(scenario, seed=seed)
    atomic_write_text(scratch / "config.toml", to_toml(
        resolved, f"{scenario.name}, seed {seed}: the complete resolved configuration of this run\n"
                  f"(from {scenario.source}); `qolo run {out_dir / 'config.toml'}` reproduces it"))
    atomic_write_json(scratch / "metrics.json", summary)
    return summary, video_name, video_error


def _redraw_figures(run_dir: Path) -> None:
    """``qolo figures``' run figures of the run in ``run_dir``, into its ``figures/`` (drawn from
    this run, never copied: figures of the run replaced would show another run)."""
    from experiments.figures import plot_run

    try:
        plot_run(run_dir, run_dir / FIGURES_DIR)
    except Exception as exc:  # noqa: BLE001 - a figure never fails the run; said in the log
        log.warning("%s: figures not redrawn (%s); `qolo figures` draws them", run_dir, exc)


def _padded(per_step: list) -> np.ndarray:
    """(T, K, 3) array of per-step (x, y, r) circles, NaN-padded to the most seen in a step."""
    rows = [np.zeros((0, 3)) if c is None else np.asarray(c, float).reshape(-1, 3) for c in per_step]
    out = np.full((len(rows), max((len(r) for r in rows), default=0), 3), np.nan)
    for k, r in enumerate(rows):
        out[k, :len(r)] = r
    return out
