"""Interactive viewer of a scenario's closed loop (``qolo view``): MuJoCo's viewer, pause and step.

The loop is the dm_control environment (``experiments.envs.dmc``) with the pipeline as the agent
(``residual`` actions of zero: the executed command is the pipeline's), drawn by
``mujoco.viewer.launch_passive`` over the world's own model and data, paced at ``speed`` × real
time.  As in the environments, the controller has no wall-clock deadline and a scenario's
``[faults]`` are not injected (``qolo run`` does both).  Keys (besides the viewer's own camera and visualisation keys):

- ``Space``: pause / resume;
- ``→`` (right arrow): one control step (0.05 s) while paused.

The camera tracks Qolo; the pipeline's view of the last step is drawn over the scene: LIDAR
returns (red dots), tracked obstacles (translucent blue discs of their enlarged radius) and the
target estimate (a green marker above it).  The episode ends paused on its last step (goal, lost target or time
limit) and stays open until the window is closed; ``max_steps`` pauses earlier.  The viewer needs
a desktop (GLFW on an X/Wayland display): run it with ``MUJOCO_GL=glfw`` (``qolo view`` does).
"""

from __future__ import annotations

import logging
import threading
import time
import warnings
from dataclasses import dataclass
from typing import Any, Callable, Optional

import numpy as np

from sim import constants as C

__all__ = ["ViewerOptions", "PauseControl", "run_viewer", "ViewerUnavailable", "KEY_SPACE",
           "KEY_RIGHT"]

log = logging.getLogger(__name__)

KEY_SPACE = 32  # GLFW key codes, as the viewer's key_callback receives them
KEY_RIGHT = 262


class ViewerUnavailable(RuntimeError):
    """No desktop display: GLFW cannot open a window."""


def _require_display() -> None:
    """Fail with one line before anything is built when GLFW cannot reach a display (the viewer's
    own GLFW failure happens on its thread, where it cannot be reported cleanly)."""
    import glfw

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ok = glfw.init()  # the viewer initialises GLFW again: idempotent
    if not ok:
        why = "; ".join(str(w.message) for w in caught) or "glfw.init() failed"
        raise ViewerUnavailable(f"the viewer needs a desktop display (GLFW: {why}); "
                                "headless, use `qolo run SCENARIO --video`")


@dataclass(frozen=True)
class ViewerOptions:
    """What ``qolo view`` opens: the episode seed (None: the scenario's), the pace, the start."""

    seed: Optional[int] = None
    speed: float = 1.0  # × real time
    paused: bool = False  # start paused (→ steps, Space runs)
    max_steps: Optional[int] = None  # pause after this many control steps
    crowd_count: Optional[int] = None

    def __post_init__(self) -> None:
        if not self.speed > 0:
            raise ValueError(f"speed: must be > 0 (× real time), got {self.speed}")
        if self.max_steps is not None and self.max_steps < 0:
            raise ValueError(f"max_steps: must be >= 0, got {self.max_steps}")


class PauseControl:
    """Pause / single-step state shared by the viewer thread (keys) and the stepping loop."""

    def __init__(self, paused: bool = False) -> None:
        self._lock = threading.Lock()
        self._paused = bool(paused)
        self._pending = 0

    @property
    def paused(self) -> bool:
        return self._paused

    def pause(self) -> None:
        with self._lock:
            self._paused = True
            self._pending = 0

    def on_key(self, key: int) -> None:
        """The viewer's ``key_callback``: Space toggles pause, → queues one step while paused."""
        with self._lock:
            if key == KEY_SPACE:
                self._paused = not self._paused
                self._pending = 0
            elif key == KEY_RIGHT and self._paused:
                self._pending += 1

    def take_step(self) -> bool:
        """True when the loop should simulate one control step now."""
        with self._lock:
            if not self._paused:
                return True
            if self._pending:
                self._pending -= 1
                return True
            return False


def _status(env, steps: int, paused: bool, done: str) -> str:
    info = env.last_info
    cmd = np.asarray(info.get("command", np.zeros(2)), float)
    err = info.get("follow_error_m", float("nan"))
    state = f"episode over ({done})" if done else ("paused" if paused else "running")
    err_s = "" if not np.isfinite(err) else f"  follow error {err:.2f} m"
    return (f"t {info.get('sim_time_s', 0.0):.2f} s  step {steps}  [{state}]\n"
            f"v {cmd[0]:+.2f} m/s  w {cmd[1]:+.2f} rad/s{err_s}\n"
            f"collisions {info.get('collisions', 0)}\nSpace: pause/run  Right: step")


_MAX_SCAN_MARKERS = 360  # subsampled: the user scene holds a bounded number of geoms


def _add_geom(scn, kind, size, pos, rgba) -> None:
    import mujoco

    if scn.ngeom >= scn.maxgeom:
        return
    mujoco.mjv_initGeom(scn.geoms[scn.ngeom], kind, np.asarray(size, float),
                        np.asarray(pos, float), np.eye(3).ravel(), np.asarray(rgba, np.float32))
    scn.ngeom += 1


def _draw_perception(scn, info, z: float = 0.05) -> None:
    """Replace the user scene's geoms with the pipeline's scan points, obstacles and target."""
    import mujoco

    scn.ngeom = 0
    if info is None:
        return
    pts = info["scan_points"]
    if pts is not None and len(pts):
        pts = np.asarray(pts, float)[:: max(1, len(pts) // _MAX_SCAN_MARKERS)]
        for p in pts[np.all(np.isfinite(pts), axis=1)]:
            _add_geom(scn, mujoco.mjtGeom.mjGEOM_SPHERE, (0.03, 0, 0), (p[0], p[1], z),
                      (1.0, 0.1, 0.1, 1.0))
    ob = info["obstacles"]
    for c, r in zip(np.asarray(ob.center, float).reshape(-1, 2), np.asarray(ob.radius_m, float)):
        if np.all(np.isfinite(c)) and np.isfinite(r) and r > 0:
            _add_geom(scn, mujoco.mjtGeom.mjGEOM_CYLINDER, (r, 0.005, 0), (c[0], c[1], z),
                      (0.2, 0.4, 1.0, 0.35))
    tgt = info["target"]
    if tgt is not None and tgt.visible and np.all(np.isfinite(tgt.position)):
        _add_geom(scn, mujoco.mjtGeom.mjGEOM_SPHERE, (0.1, 0, 0),
                  (tgt.position[0], tgt.position[1], 2.0), (0.1, 0.9, 0.2, 1.0))


def _track_robot(cam, model) -> None:
    import mujoco

    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = model.body(C.BASE_BODY).id
    cam.distance = 9.0
    cam.elevation = -55.0
    cam.azimuth = 90.0


def run_viewer(scenario: Any, options: ViewerOptions = ViewerOptions(),
               on_event: Callable[[str], None] = log.info,
               launch: Optional[Callable[..., Any]] = None) -> int:
    """Open ``scenario``'s closed loop in the viewer; returns the control steps simulated.

    ``on_event`` receives one line at every change of state ("running at step k", "paused at
    step k, t = … s", "episode over …"), ``launch`` is ``mujoco.viewer.launch_passive``.
    """
    from experiments.config import ScenarioConfig, load_scenario, resolve_scenario
    from experiments.schema import ScenarioError

    if not isinstance(scenario, ScenarioConfig):  # bad input is reported before any window
        scenario = load_scenario(resolve_scenario(str(scenario)))
    if options.crowd_count is not None and scenario.crowd is None:
        raise ScenarioError(f"--crowd-count: scenario {scenario.name!r} has no [crowd] table")
    if launch is None:
        _require_display()  # first: importing dm_control under MUJOCO_GL=glfw also opens GLFW
        import mujoco.viewer

        launch = mujoco.viewer.launch_passive
    import mujoco

    from experiments.envs.dmc import load

    env = load(scenario, action_mode="residual", observations=("twist",),
               crowd_count=options.crowd_count)
    seed = env.core.scenario.seed if options.seed is None else options.seed
    env.reset(seed=seed)
    zero = np.zeros(2, np.float32)  # residual 0: the pipeline's command is executed
    control = PauseControl(paused=options.paused or options.max_steps == 0)
    physics = env.physics
    model, data = physics.model.ptr, physics.data.ptr
    dt_wall = env.control_timestep() / options.speed
    steps, done = 0, ""
    handle = launch(model, data, key_callback=control.on_key, show_left_ui=False,
                    show_right_ui=False)
    try:
        with handle.lock():
            _track_robot(handle.cam, model)
            _draw_perception(handle.user_scn, env.core.last_stack_info)
        reported = None  # (paused, step) of the last event line
        t_next = time.monotonic()
        while handle.is_running():
            now = (control.paused, steps if control.paused else -1)
            if now != reported:  # a pause, a resume, or a single step while paused
                reported = now
                on_event(f"{'paused' if now[0] else 'running'} at step {steps}, "
                         f"t = {env.last_info['sim_time_s']:.2f} s")
            if done or not control.take_step():
                handle.set_texts((None, mujoco.mjtGridPos.mjGRID_TOPLEFT,
                                  _status(env, steps, control.paused, done), None))
                handle.sync()
                time.sleep(1.0 / 60.0)
                t_next = time.monotonic()
                continue
            with handle.lock():
                ts = env.step(zero)
                _draw_perception(handle.user_scn, env.core.last_stack_info)
            steps += 1
            if ts.last():
                done = env.last_info["termination"] or "time limit"
                control.pause()
                on_event(f"episode over at step {steps}: {done}")
            elif options.max_steps is not None and steps == options.max_steps:
                control.pause()
            handle.set_texts((None, mujoco.mjtGridPos.mjGRID_TOPLEFT,
                              _status(env, steps, control.paused, done), None))
            handle.sync()
            t_next += dt_wall
            wait = t_next - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            else:  # slower than the requested pace: do not try to catch up
                t_next = time.monotonic()
    finally:
        handle.close()
        env.close()
    return steps
