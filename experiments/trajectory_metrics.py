"""Score a recorded trajectory (a real robot run, or an exported simulated one) with the metrics
engine of the simulated episodes (``experiments.metrics``: ``StepMeter`` → ``MetricsRecorder``).

Schema of a recording (``qolo metrics TRAJECTORY``), one of two formats:

- an ``.npz`` file with the arrays
  - ``t`` (T,): time (s), strictly increasing at a constant step;
  - ``dt`` (), optional: the nominal control period (s) the metrics' rates use (default: the
    median step of ``t``; a recorder's clock drifts by rounding, its period does not);
  - ``pose`` (T, 3): robot x, y (m), θ (rad) in the world frame;
  - ``command`` (T, 2): executed command v (m/s), ω (rad/s);
  - ``twist`` (T, 2), optional: measured v, ω (default: ``command``); judges at-fault contacts
    and the time to collision;
  - ``people`` (T, P, 2): tracked people's x, y (m), NaN where a person is not present;
  - ``people_id`` (P,) integers, optional (default 0..P−1);
  - ``people_radius`` (P,), optional (default 0.3 m, a shoulder half-width);
  - ``people_velocity`` (T, P, 2), optional (default: backward finite differences of
    ``people``, 0 at a track's first step);
  - ``target_id`` (), optional: the ``people_id`` of the person to follow (the following task);
  - ``goal`` (2,) and ``goal_tolerance_m`` () (default 0.3 m), optional: the goal task.
- a folder of CSV files (header row, comma separated):
  - ``robot.csv``: ``t,x,y,theta,v,omega`` and optionally ``v_measured,omega_measured``;
  - ``people.csv``, optional: ``t,id,x,y`` and optionally ``radius`` and ``vx,vy``; one row per
    person and time, each ``t`` one of ``robot.csv``'s;
  - ``task.toml``, optional: ``goal = [x, y]``, ``goal_tolerance_m``, ``target_id``, ``dt``.

Every metric of metrics.json that the recording determines is computed by the same code as a
simulated run's.  Those that need the simulator are null and named in ``unavailable``
(:data:`UNAVAILABLE`): contacts (MuJoCo) and everything that depends on them (``collisions*``,
``success``, the ``nav`` outcome), contact forces, distances to static obstacles (MuJoCo's
geometry), the controller's command status, perception's target visibility, compute times, the
counterfactual crowd and the group intrusions (a recording has no groups).  The people's classes
and the pipeline description are not recorded.
Scoring stops at the first step within the goal tolerance, where a simulated episode ends.
``export_run`` (``qolo metrics RUN --export FILE``) writes a run folder in this schema.
"""

from __future__ import annotations

import csv
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from experiments.config import MetricsConfig, load_scenario
from experiments.episode import path_efficiency_summary
from experiments.io import atomic_savez
from experiments.metrics import MetricsRecorder, StepMeter
from experiments.schema import ScenarioError, parse_dataclass, read_toml
from pipeline.types import CommandStatus

__all__ = ["Recording", "TrajectoryError", "UNAVAILABLE", "load_recording", "score_recording",
           "export_run", "metrics_config"]

DEFAULT_RADIUS_M = 0.3
DEFAULT_GOAL_TOLERANCE_M = 0.3

#: metrics.json's keys (dotted) that need the simulator: null in a recording's metrics.
UNAVAILABLE: Tuple[str, ...] = (
    "success", "collisions", "collisions_pedestrians", "collisions_obstacles",
    "collisions_at_fault", "collisions_not_at_fault", "max_contact_force_n", "min_clearance_m",
    "min_clearance_obstacles_m", "target.lost_frames", "target.visibility_ratio", "compute",
    "realtime_factor", "wall_time_s", "solver_failures", "command_status", "control.fallback_share",
    "detection", "nav.outcome", "nav.timeout", "nav.spl", "nav.collisions_wall",
    "nav.collisions_obstacle", "nav.collisions_person", "nav.clearing_distance_min_m",
    "nav.clearing_distance_avg_m", "min_clearance_by_class_m", "pipeline", "faults",
    "counterfactual", "video",
    # A recording does not say who walks with whom (the crowd's groups).
    "social.group_intrusion_s", "social.group_intrusions",
)


class TrajectoryError(ScenarioError):
    """A recording is malformed: the message names the file and the array or column."""


@dataclass(frozen=True)
class Recording:
    """A recording in the module docstring's schema, validated (arrays as float64)."""

    source: str
    t: np.ndarray  # (T,)
    pose: np.ndarray  # (T, 3)
    command: np.ndarray  # (T, 2)
    twist: np.ndarray  # (T, 2)
    people: np.ndarray  # (T, P, 2), NaN absent
    people_id: np.ndarray  # (P,) int
    people_radius: np.ndarray  # (P,)
    people_velocity: np.ndarray  # (T, P, 2)
    target_id: Optional[int] = None
    goal: Optional[np.ndarray] = None
    goal_tolerance_m: float = DEFAULT_GOAL_TOLERANCE_M
    dt_s: float = 0.05


# --------------------------------------------------------------------------- validation
def _array(src: str, name: str, value: Any, shape: Sequence[Optional[int]],
           nan_ok: bool = False) -> np.ndarray:
    """``value`` as a float array of ``shape`` (None: any length), finite (or NaN when allowed)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{src}: {name}: expected numbers") from None
    if a.ndim != len(shape) or any(n is not None and a.shape[i] != n for i, n in enumerate(shape)):
        want = "(" + ", ".join("N" if n is None else str(n) for n in shape) + ("," if len(shape) == 1 else "") + ")"
        raise TrajectoryError(f"{src}: {name}: expected shape {want}, got {a.shape}")
    bad = np.isinf(a) if nan_ok else ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise TrajectoryError(f"{src}: {name}: non-finite value at index {idx}")
    return a


def _build(src: str, arrays: Mapping[str, Any],
           files: Optional[Mapping[str, str]] = None) -> Recording:
    """Validate the schema's arrays into a :class:`Recording`; ``files`` names the file each array
    came from when it is not ``src`` (a CSV folder's)."""
    def at(name: str) -> str:
        return (files or {}).get(name, src)

    for req in ("t", "pose", "command"):
        if req not in arrays:
            raise TrajectoryError(f"{at(req)}: {req}: required array missing")
    t = _array(at("t"), "t", arrays["t"], (None,))
    n = t.size
    if n == 0:
        raise TrajectoryError(f"{at('t')}: t: no time steps")
    dt = np.diff(t)
    if (dt <= 0).any():
        raise TrajectoryError(f"{at('t')}: t: not strictly increasing (index {int(np.argmax(dt <= 0)) + 1})")
    if dt.size and np.abs(dt - np.median(dt)).max() > 1e-6 * max(1.0, float(np.median(dt))):
        raise TrajectoryError(f"{at('t')}: t: the time step is not constant (resample the recording)")
    period = float(np.median(dt)) if dt.size else 0.05
    if "dt" in arrays:
        period = float(_array(at("dt"), "dt", arrays["dt"], ()))
        if period <= 0 or (dt.size and abs(period - float(np.median(dt))) > 1e-3 * period):
            raise TrajectoryError(f"{at('dt')}: dt: {period:g} s is not the step of t")
    pose = _array(at("pose"), "pose", arrays["pose"], (n, 3))
    command = _array(at("command"), "command", arrays["command"], (n, 2))
    twist = _array(at("twist"), "twist", arrays["twist"], (n, 2)) if "twist" in arrays else command
    people = (_array(at("people"), "people", arrays["people"], (n, None, 2), nan_ok=True)
              if "people" in arrays else np.zeros((n, 0, 2)))
    p = people.shape[1]
    half = np.isnan(people).any(axis=2) & ~np.isnan(people).all(axis=2)
    if half.any():
        k, i = (int(v) for v in np.argwhere(half)[0])
        raise TrajectoryError(f"{at('people')}: people: step {k}, person {i}: one coordinate is NaN")
    ids = (_array(at("people_id"), "people_id", arrays["people_id"], (p,))
           if "people_id" in arrays else np.arange(p, dtype=float))
    if (ids != np.round(ids)).any() or len(set(ids.tolist())) != p:
        raise TrajectoryError(f"{at('people_id')}: people_id: expected distinct integers")
    radius = (_array(at("people_radius"), "people_radius", arrays["people_radius"], (p,))
              if "people_radius" in arrays else np.full(p, DEFAULT_RADIUS_M))
    if (radius < 0).any():
        raise TrajectoryError(f"{at('people_radius')}: people_radius: expected values >= 0")
    if "people_velocity" in arrays:
        vel = _array(at("people_velocity"), "people_velocity", arrays["people_velocity"], (n, p, 2), nan_ok=True)
    else:
        vel = np.zeros_like(people)
        if n > 1:
            vel[1:] = np.diff(people, axis=0) / dt[:, None, None]
    vel = np.where(np.isfinite(people).all(axis=2)[..., None] & np.isfinite(vel), vel, 0.0)
    target = None
    if "target_id" in arrays:
        tid = _array(at("target_id"), "target_id", arrays["target_id"], ())
        if float(tid) not in set(ids.tolist()):
            raise TrajectoryError(f"{at('target_id')}: target_id: {float(tid):g} is not one of people_id")
        target = int(tid)
    goal = _array(at("goal"), "goal", arrays["goal"], (2,)) if "goal" in arrays else None
    tol = DEFAULT_GOAL_TOLERANCE_M
    if "goal_tolerance_m" in arrays:
        tol = float(_array(at("goal_tolerance_m"), "goal_tolerance_m", arrays["goal_tolerance_m"], ()))
        if tol < 0:
            raise TrajectoryError(f"{at('goal_tolerance_m')}: goal_tolerance_m: expected a value >= 0")
    return Recording(src, t, pose, command, twist, people, ids.astype(np.int64), radius, vel,
                     target, goal, tol, period)


def _read_npz(path: Path) -> Recording:
    try:
        with np.load(path, allow_pickle=False) as d:
            arrays = {k: d[k] for k in d.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise TrajectoryError(f"{path}: not a readable .npz file ({type(exc).__name__})") from None
    return _build(str(path), arrays)


def _read_csv(path: Path, required: Sequence[str], optional: Sequence[str]) -> Dict[str, np.ndarray]:
    """Columns of ``path`` by name (floats); every row complete."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"{path}: not readable ({type(exc).__name__})") from None
    if not rows:
        raise TrajectoryError(f"{path}: empty (expected a header row)")
    header = [h.strip() for h in rows[0]]
    for col in required:
        if col not in header:
            raise TrajectoryError(f"{path}: {col}: required column missing")
    cols: Dict[str, List[float]] = {h: [] for h in header if h in (*required, *optional)}
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise TrajectoryError(f"{path}: line {line}: {len(row)} fields, header has {len(header)}")
        for h, v in zip(header, row):
            if h in cols:
                try:
                    x = float(v)
                except ValueError:
                    x = float("nan")
                if not np.isfinite(x):
                    raise TrajectoryError(f"{path}: {h}: line {line}: expected a finite number, "
                                          f"got {v[:40]!r}")
                cols[h].append(x)
    return {h: np.asarray(v, float) for h, v in cols.items()}


def _read_folder(folder: Path) -> Recording:
    robot_csv = folder / "robot.csv"
    if not robot_csv.is_file():
        raise TrajectoryError(f"{robot_csv}: required file missing")
    r = _read_csv(robot_csv, ("t", "x", "y", "theta", "v", "omega"), ("v_measured", "omega_measured"))
    if r["t"].size == 0:
        raise TrajectoryError(f"{robot_csv}: t: no time steps")
    arrays: Dict[str, Any] = {"t": r["t"], "pose": np.column_stack([r["x"], r["y"], r["theta"]]),
                              "command": np.column_stack([r["v"], r["omega"]])}
    if "v_measured" in r and "omega_measured" in r:
        arrays["twist"] = np.column_stack([r["v_measured"], r["omega_measured"]])
    people_csv = folder / "people.csv"
    if people_csv.is_file():
        pc = _read_csv(people_csv, ("t", "id", "x", "y"), ("radius", "vx", "vy"))
        if (pc["id"] != np.round(pc["id"])).any():
            raise TrajectoryError(f"{people_csv}: id: expected integers")
        ids = np.unique(pc["id"])
        col = np.searchsorted(ids, pc["id"])
        pairs = np.unique(np.column_stack([pc["t"], pc["id"]]), axis=0, return_counts=True)[1]
        if (pairs > 1).any():
            raise TrajectoryError(f"{people_csv}: t, id: a person has two rows at one time")
        row = np.searchsorted(r["t"], pc["t"])
        near = np.clip(row, 0, len(r["t"]) - 1)
        off = np.abs(r["t"][near] - pc["t"]) > 1e-9
        if off.any():
            raise TrajectoryError(f"{people_csv}: t: line {int(np.argmax(off)) + 2}: "
                                  f"{pc['t'][off][0]:g} is not a time of robot.csv")
        people = np.full((len(r["t"]), ids.size, 2), np.nan)
        people[near, col] = np.column_stack([pc["x"], pc["y"]])
        arrays.update(people=people, people_id=ids)
        if "radius" in pc:  # a person's radius: the largest the tracker gave it
            radius = np.zeros(ids.size)
            np.maximum.at(radius, col, pc["radius"])
            arrays["people_radius"] = radius
        if "vx" in pc and "vy" in pc:
            vel = np.zeros_like(people)
            vel[near, col] = np.column_stack([pc["vx"], pc["vy"]])
            arrays["people_velocity"] = vel
    task_toml = folder / "task.toml"
    if task_toml.is_file():
        task = read_toml(task_toml, "task file")
        for k, v in task.items():
            if k not in ("goal", "goal_tolerance_m", "target_id", "dt"):
                raise TrajectoryError(f"{task_toml}: {k}: unknown key; allowed keys here: goal, "
                                      "goal_tolerance_m, target_id, dt")
            arrays[k] = v
    files = {k: str(robot_csv) for k in ("t", "pose", "command", "twist")}
    files.update({k: str(people_csv) for k in ("people", "people_id", "people_radius",
                                               "people_velocity")})
    files.update({k: str(task_toml) for k in ("goal", "goal_tolerance_m", "target_id", "dt")})
    return _build(str(folder), arrays, files)


def load_recording(path: Path) -> Recording:
    """The recording at ``path``: an ``.npz`` file or a folder of CSV files (module docstring)."""
    path = Path(path)
    if path.is_dir():
        return _read_folder(path)
    if not path.is_file():
        raise TrajectoryError(f"{path}: no such file or folder")
    return _read_npz(path)


def metrics_config(assignments: Sequence[Tuple[str, Any]], source: str = "--set") -> MetricsConfig:
    """The metrics thresholds with ``metrics.KEY=VALUE`` assignments applied (checked as in a
    scenario file)."""
    table: Dict[str, Any] = {}
    for key, value in assignments:
        head, _, rest = key.partition(".")
        if head != "metrics" or not rest or "." in rest:
            raise TrajectoryError(f"{source}: {key}: only metrics.KEY can be set here")
        table[rest] = value
    return parse_dataclass(MetricsConfig, table, "metrics", source)


# --------------------------------------------------------------------------- scoring
def _null(out: Dict[str, Any], dotted: str) -> None:
    node = out
    *parents, last = dotted.split(".")
    for p in parents:
        node = node.setdefault(p, {})
    node[last] = None


def score_recording(rec: Recording, config: Optional[MetricsConfig] = None,
                    name: Optional[str] = None) -> Dict[str, Any]:
    """metrics.json's dict for ``rec``: the recorder of the simulated episodes fed the recorded
    arrays step by step; the keys of :data:`UNAVAILABLE` null and listed in ``unavailable``.
    ``config``: the thresholds (default: the defaults of ``[metrics]``)."""
    config = MetricsConfig() if config is None else config
    index = {int(i): k for k, i in enumerate(rec.people_id)}
    target_index = index[rec.target_id] if rec.target_id is not None else -1
    meter = StepMeter(config, rec.goal)
    recorder = MetricsRecorder(config=config, dt_s=rec.dt_s, goal=rec.goal,
                               goal_tolerance_m=rec.goal_tolerance_m, target_index=target_index,
                               has_target=rec.target_id is not None)
    none = np.zeros(0, dtype=np.int64)  # no contacts: unknown without the simulator
    for k in range(rec.t.size):
        people = rec.people[k]
        active = np.isfinite(people).all(axis=1)
        tv = rec.people_velocity[k, target_index] if target_index >= 0 else None
        m = meter.measure(rec.pose[k], people, rec.people_radius, active, target_index, tv,
                          none, none, robot_twist=rec.twist[k], ped_velocities=rec.people_velocity[k])
        recorder.record(rec.t[k], rec.pose[k], tuple(rec.command[k]), CommandStatus.OK.value, m,
                        0.0, np.inf, {}, None)
        if recorder.goal_reached:  # a simulated episode ends there too
            break
    out = recorder.summary(name or Path(rec.source).stem, 0, 0.0, 0.0)
    out["seed"] = None
    out["pedestrian_path_efficiency"] = path_efficiency_summary(
        list(rec.people[: len(recorder.t)]), rec.people.shape[1])
    for key in UNAVAILABLE:
        _null(out, key)
    out["unavailable"] = list(UNAVAILABLE)
    out["source"] = rec.source
    return out


# --------------------------------------------------------------------------- export
def export_run(run_dir: Path, dest: Path) -> Tuple[Path, MetricsConfig]:
    """Write the run folder's ``trajectory.npz`` (with its ``config.toml``'s goal and target) as a
    recording ``.npz`` at ``dest``; returns it and the run's metrics thresholds."""
    run_dir = Path(run_dir)
    traj = run_dir / "trajectory.npz"
    for need in (run_dir / "config.toml", traj):
        if not need.is_file():
            raise TrajectoryError(f"{need}: missing (expected a run folder of `qolo run`)")
    scenario = load_scenario(run_dir / "config.toml")
    try:
        with np.load(traj, allow_pickle=False) as d:
            src = {k: d[k] for k in d.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise TrajectoryError(f"{traj}: not a readable .npz file ({type(exc).__name__})") from None
    for k in ("t", "pose", "command", "twist", "peds", "ped_radii", "target_index"):
        if k not in src:
            raise TrajectoryError(f"{traj}: {k}: required array missing")
    peds = src["peds"]
    arrays: Dict[str, Any] = {
        "t": src["t"], "pose": src["pose"], "command": src["command"], "twist": src["twist"],
        "people": peds, "people_id": np.arange(peds.shape[1]), "people_radius": src["ped_radii"],
        "dt": np.array(float(scenario.sim.physics.control_dt_s)),
    }
    if "ped_velocities" in src:
        arrays["people_velocity"] = src["ped_velocities"]
    if int(src["target_index"]) >= 0 and scenario.target is not None:
        arrays["target_id"] = np.array(int(src["target_index"]))
    if scenario.goal is not None:
        arrays["goal"] = np.asarray(scenario.goal.position, float)
        arrays["goal_tolerance_m"] = np.array(float(scenario.goal.tolerance_m))
    _build(str(traj), arrays)  # what is written is a valid recording
    atomic_savez(Path(dest), **arrays)
    return Path(dest), scenario.metrics
