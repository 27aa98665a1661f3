"""The demo pictures of the README and the manual, made from the deterministic demo: ``make docs-images`` (or
``python -m experiments.docs_images [--out DIR]``).

The demo scenario (``experiments.cli.DEMO_SCENARIO``, its own seed) runs to the last picture's
time; at each picture's time (``PICTURES``) the video's composite frame (3-D view, map, HUD:
``experiments.video.VideoComposer``) is saved as a PNG, uncompressed by the video encoder.  Beside
them, ``demo_frames.json`` records what each picture shows (time, pose, command, statuses,
following error, clearance, the target's position) and the picture's SHA-256, so a test can tell
without rendering that the committed pictures still show today's demo: a headless run to the
picture's time must reproduce the recorded state, and the PNG must be the one recorded.
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":  # offscreen EGL, before mujoco is imported (as the qolo CLI does)
    os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import hashlib  # noqa: E402
import logging  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, Dict, List, Optional, Sequence, Tuple  # noqa: E402

import numpy as np  # noqa: E402

from experiments.episode import Episode, Hook, StepRecord  # noqa: E402
from experiments.io import atomic_path, atomic_write_json  # noqa: E402
from experiments.map_view import FrameState  # noqa: E402
from experiments.video import frame_state  # noqa: E402

__all__ = ["PICTURES", "SIDECAR", "DOCS_DIR", "frame_record", "demo_states", "make_docs_images"]

log = logging.getLogger(__name__)

DOCS_DIR = Path(__file__).resolve().parents[1] / "docs"
#: (file name, simulated time in s) of each picture
PICTURES: Tuple[Tuple[str, float], ...] = (("demo_frame_08s.png", 8.0), ("demo_frame_22s.png", 22.0))
SIDECAR = "demo_frames.json"
_DIGITS = 4  # the recorded state's rounding: far below what the HUD shows, above float noise


def _r(x: Any) -> Any:
    if x is None:
        return None
    a = np.round(np.asarray(x, float), _DIGITS)
    return a.tolist() if a.ndim else float(a)


def frame_record(state: FrameState) -> Dict[str, Any]:
    """What a picture of ``state`` shows, as JSON (rounded to ``_DIGITS`` decimals)."""
    peds = np.asarray(state.peds, float).reshape(-1, 2)
    target = peds[state.target_index] if 0 <= state.target_index < len(peds) else None
    return {
        "t_s": _r(state.t_s), "pose": _r(state.pose), "command": _r(state.command),
        "command_status": state.command_status, "perception_status": state.perception_status,
        "following_error_m": _r(state.following_error_m), "min_clearance_m": _r(state.min_clearance_m),
        "target": _r(target),
    }


class _Capture(Hook):
    """At each wanted time: the frame state (and, with a composer, the composite frame)."""

    def __init__(self, episode: Episode, times: Sequence[float], composer: Any = None) -> None:
        self.episode, self.composer = episode, composer
        self.times = sorted(float(t) for t in times)
        self.states: Dict[float, FrameState] = {}
        self.frames: Dict[float, np.ndarray] = {}

    def on_step(self, record: StepRecord) -> None:
        ep, obs, dec = self.episode, record.obs, record.decision
        state = frame_state(obs.t_s, obs.truth.pose, dec.command, dec.info, obs.peds, ep.metrics,
                            ep.goal)
        if self.composer is not None:
            self.composer.track(state)
        for t in self.times:
            # The video's frame sampled at t is drawn at the control step whose period holds t.
            if t not in self.states and obs.t_s >= t - 1e-9:
                self.states[t] = state
                if self.composer is not None:
                    self.frames[t] = self.composer.compose(ep.world.data, self.composer.shown(state))


def _episode(times: Sequence[float]) -> Episode:
    from experiments.cli import DEMO_SCENARIO
    from experiments.config import load_scenario, resolve_scenario

    scenario = load_scenario(resolve_scenario(DEMO_SCENARIO))
    dt = scenario.sim.physics.control_dt_s
    # Only as long as the last picture needs: the run before it is the same (duration only
    # sets the number of steps).
    scenario = dataclasses.replace(scenario, duration_s=max(times) + dt)
    ep = Episode(scenario, scenario.seed)
    ep.with_field = True  # as in a run with a video: the map draws the DS field
    return ep


def demo_states(times: Sequence[float]) -> Dict[float, FrameState]:
    """The demo's frame states at ``times``, headless (no rendering)."""
    ep = _episode(times)
    ep.reset()
    cap = _Capture(ep, times)
    ep.hooks.append(cap)  # after reset, as the runner adds its frame hook
    ep.run(None)
    return cap.states


def make_docs_images(out_dir: Path = DOCS_DIR,
                     pictures: Sequence[Tuple[str, float]] = PICTURES) -> Dict[str, Any]:
    """Render ``pictures`` of the demo into ``out_dir`` and write the sidecar; returns it."""
    import tempfile

    from PIL import Image

    from experiments.video import open_video

    times = [t for _, t in pictures]
    ep = _episode(times)
    ep.reset()
    world = ep.world
    with tempfile.TemporaryDirectory() as tmp:  # the composer's encoder gets no frame: no file
        composer, why = open_video(world.model, ep.scenario.render, Path(tmp) / "unused.mp4",
                                   ep.dt_s, world.spec.obstacles)
        if composer is None:
            raise RuntimeError(f"offscreen rendering unavailable: {why}")
        cap = _Capture(ep, times, composer)
        ep.hooks.append(cap)
        try:
            ep.run(None)
        finally:
            composer.abort()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    doc: Dict[str, Any] = {
        "made_by": "make docs-images (python -m experiments.docs_images)",
        "scenario": ep.scenario.name, "seed": ep.seed,
        "size": [ep.scenario.render.width, ep.scenario.render.height], "pictures": {}}
    for name, t in pictures:
        with atomic_path(out_dir / name) as tmp_path:
            Image.fromarray(cap.frames[t]).save(tmp_path, format="PNG")
        digest = hashlib.sha256((out_dir / name).read_bytes()).hexdigest()
        doc["pictures"][name] = {**frame_record(cap.states[t]), "sha256": digest}
    atomic_write_json(out_dir / SIDECAR, doc, sort_keys=False)
    return doc


BASELINES_PICTURE = "baselines_summary.png"


def baselines_picture(sweep_dir: Path, out_dir: Path = DOCS_DIR) -> Path:
    """``docs/baselines_summary.png``: the summary figure of a finished ``qolo sweep baselines``
    folder (``experiments.figures.plot_sweep``; the sweep itself takes minutes, so it is given)."""
    import shutil
    import tempfile

    from experiments.figures import plot_sweep

    with tempfile.TemporaryDirectory() as tmp:
        drawn = plot_sweep(Path(sweep_dir), Path(tmp))
        with atomic_path(Path(out_dir) / BASELINES_PICTURE) as tmp_path:
            shutil.copyfile(drawn, tmp_path)
    return Path(out_dir) / BASELINES_PICTURE


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.docs_images",
                                description="the demo pictures of the README and the manual, from the deterministic demo")
    p.add_argument("--out", default=str(DOCS_DIR), help="output folder (default: docs/)")
    p.add_argument("--baselines", default=None, metavar="SWEEP_DIR",
                   help="also draw baselines_summary.png from this finished `qolo sweep baselines` "
                        "folder (e.g. runs/sweeps/baselines)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args.baselines is not None:  # checked first: a bad folder is refused before the demo runs
        from experiments.schema import ScenarioError

        try:
            print(baselines_picture(Path(args.baselines), Path(args.out)))
        except ScenarioError as exc:
            print(f"{p.prog}: error: {exc}", file=sys.stderr)
            return 2
    doc = make_docs_images(Path(args.out))
    for name, rec in doc["pictures"].items():
        v, w = rec["command"]
        print(f"{Path(args.out) / name}: t = {rec['t_s']:.2f} s, v = {v:+.2f} m/s, ω = {w:+.2f} rad/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
