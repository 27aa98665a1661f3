"""Fixed, seeded inputs for ``qolo bench``: frames recorded from a crowd scenario, generated on demand.

Nothing is stored on disk: :func:`record_frames` runs the ``demo_crowd_follow`` world (the
scenario's own stack drives the robot, so the scans see a moving robot among walking people) for
a few seconds and keeps, at every control step, exactly what the pipeline is given in
``experiments.runner.run_episode``: the scans, the noisy robot estimate, the people detections and
the time.  The same seed gives the same frames (the world, the detector and the stack are seeded),
so every bench run times the same inputs; generation takes < 1 s per simulated second.

The crowd has ``n_people`` people in total (the walking target + ``n_people − 1`` social-force
pedestrians); ``beams`` is the number of beams per LIDAR (two LIDARs).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Any, Optional, Sequence, Tuple

from experiments.config import ScenarioConfig, load_scenario, resolve_scenario
from experiments.episode import Episode
from pipeline.types import PeopleDetections, RobotState, Scan

__all__ = ["Frame", "Recording", "bench_scenario", "record_frames"]

log = logging.getLogger(__name__)

DEFAULT_SCENARIO = "demo_crowd_follow"


@dataclass(frozen=True)
class Frame:
    """One control step's pipeline input (what ``Stack.step`` receives)."""

    t_s: float
    scans: Tuple[Scan, ...]
    robot: RobotState
    people: PeopleDetections


@dataclass(frozen=True)
class Recording:
    """Frames of one scenario run; ``scenario`` is the (modified) scenario that produced them."""

    scenario: ScenarioConfig
    beams: int
    n_people: int
    frames: Tuple[Frame, ...]

    @property
    def name(self) -> str:
        return f"{self.scenario.name}:2x{self.beams}:{self.n_people}people"


def bench_scenario(beams: int = 360, n_people: int = 10, name: str = DEFAULT_SCENARIO,
                   duration_s: Optional[float] = None,
                   overrides: Sequence[Tuple[str, Any]] = ()) -> ScenarioConfig:
    """The scenario ``name`` with ``beams`` beams per LIDAR and ``n_people`` people in total
    (and further dotted-key ``overrides``, as ``--set``)."""
    path = resolve_scenario(name)
    sc = load_scenario(path)
    n_target = 1 if sc.target is not None else 0
    n_scripted = len(sc.pedestrians) + n_target
    if sc.crowd is None:
        raise ValueError(f"{name}: the bench scenario needs a [crowd] table")
    over = [("crowd.count", max(0, int(n_people) - n_scripted)), ("sim.lidar.beams", int(beams))]
    if duration_s is not None:
        over.append(("duration_s", float(duration_s)))
    over.extend(overrides)
    sc = load_scenario(path, over)  # the --set mechanism: validated like the file
    if sc.crowd.density_ppsm is not None:  # a count replaces the file's density
        sc = dataclasses.replace(sc, crowd=dataclasses.replace(sc.crowd, density_ppsm=None))
    return sc


def record_frames(beams: int = 360, n_people: int = 10, seconds: float = 5.0, seed: int = 0,
                  name: str = DEFAULT_SCENARIO) -> Recording:
    """Run the scenario's world in closed loop with its own stack and record every control step."""
    sc = bench_scenario(beams, n_people, name)
    ep = Episode(sc, seed)
    ep.reset()
    frames = []
    for _ in range(max(1, int(round(seconds / ep.dt_s)))):
        obs = ep.observe()
        frames.append(Frame(obs.t_s, obs.scans, obs.estimate, obs.people))
        dec = ep.decide(obs)
        ep.apply(dec.command.v_mps, dec.command.omega_radps)
        ep.advance()
    world = ep.world
    log.info("recorded %d frames of %s (2x%d beams, %d people)", len(frames), sc.name, beams,
             world.n_peds)
    return Recording(sc, int(beams), int(world.n_peds), tuple(frames))
