"""The one episode loop: reset, then per control step observe → policy → world → record.

Used by the runner (``experiments.runner.run_episode``), the learning environments
(``experiments.envs.core.QoloCore``), the soak and the bench's closed loop::

    ep = Episode(scenario, seed, policy, hooks=[...])
    ep.reset()
    while not ep.done:
        ep.step()           # observe → decide → apply → measure → (hooks) → advance
    ep.summary()            # the metrics.json dict

Rates: the pipeline runs at 20 Hz (``sim.physics.control_dt_s``), the crowd at 20 Hz (bodies at
100 Hz) and the physics at ≈500 Hz inside ``World.advance``.  An environment drives the same
pieces in its own order (``apply`` the agent's command, ``advance``, ``observe``, ``measure``).

Extension points, all small protocols:

- :class:`Policy` maps an :class:`Observation` to a command (``experiments.wiring.StackPolicy``
  wraps the pipeline stack);
- :class:`Hook` sees every step at defined points: ``on_observation`` (may return an edited
  observation: fault injection), ``on_decision`` (the command and the stack's info) and
  ``on_step`` (the step's record, before the world advances: trajectory, recording, video,
  monitoring);
- :class:`Evaluator` scores the policy's outputs against the ground truth (perception scoring).

The fault injector of the scenario's ``[faults]`` (``experiments.faults``) is the first hook.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Protocol, Sequence, Tuple

import numpy as np

from experiments.config import ScenarioConfig
from experiments.metrics import (
    FOOTPRINT_RADIUS_M,
    MetricsRecorder,
    StepMeasures,
    StepMeter,
    capsule_point_distance,
)
from experiments.schema import ScenarioError
from experiments.social_metrics import group_discs, group_intrusion_summary
from experiments.wiring import GroundTruthView, build_detector, build_policy, build_world
from pipeline.types import Command, PeopleDetections, RobotState, Scan
from sim.crowd.spawn import SpawnError
from sim.world import Contacts, PedestrianTruth, World

__all__ = ["Observation", "Decision", "StepRecord", "Policy", "Hook", "Evaluator", "Episode",
           "path_efficiency_summary"]


@dataclass(frozen=True)
class Observation:
    """What the policy sees at control step ``k`` (``estimate``, ``scans``, ``people``) and the
    ground truth of the same instant (``truth``, ``peds``, ``ground_truth``: experiments/ only)."""

    k: int
    t_s: float
    truth: RobotState
    estimate: RobotState
    scans: Tuple[Scan, ...]
    people: PeopleDetections
    peds: PedestrianTruth
    ground_truth: GroundTruthView


@dataclass(frozen=True)
class Decision:
    """The policy's command for one observation, its info dict and its wall-clock cost."""

    command: Command
    info: Dict[str, Any]
    step_ms: float

    @property
    def timings_ms(self) -> Dict[str, float]:
        """Per-stage timings of the stack plus the whole ``step``."""
        t = dict(self.info.get("timings_ms", {}))
        t["step"] = self.step_ms
        return t


@dataclass(frozen=True)
class StepRecord:
    """One executed control step: observation, decision, contacts and measures."""

    obs: Observation
    decision: Decision
    contacts: Contacts
    measures: StepMeasures


class Evaluator(Protocol):
    """Scores a policy's per-step info against the ground truth (``summary()`` → metrics.json)."""

    def __call__(self, info: Dict[str, Any], gt: GroundTruthView) -> None: ...

    def summary(self) -> Dict[str, Any]: ...


class Policy(Protocol):
    """Maps an observation to a command.  ``stack`` is the pipeline stack behind the policy (None
    for a policy without one): compute faults and the environments' observations need it."""

    stack: Any

    def reset(self) -> None: ...

    def step(self, obs: Observation, with_field: bool = False) -> Tuple[Command, Dict[str, Any]]: ...

    def describe(self) -> Dict[str, Any]: ...

    def make_evaluator(self) -> Optional[Evaluator]: ...


class Hook:
    """Called by :class:`Episode` at defined points of every step (override what you need)."""

    def on_observation(self, obs: Observation) -> Observation:
        """Before the policy: return ``obs`` or an edited copy (faults edit scans, people, pose)."""
        return obs

    def on_decision(self, obs: Observation, decision: Decision) -> None:
        """After the policy, before the command is applied."""

    def on_step(self, record: StepRecord) -> None:
        """After the step was measured and recorded, before the world advances."""


class Episode:
    """One seeded episode of ``scenario``: world, people detector, policy, hooks and metrics.

    ``policy`` None builds the scenario's pipeline stack (``experiments.wiring.build_policy``);
    ``policy=False`` runs without one (an environment whose agent gives every command).
    ``with_field``: ask the policy for the DS-field arrows every ``field_every``-th step (recording).
    """

    def __init__(self, scenario: ScenarioConfig, seed: Optional[int] = None, policy: Any = None,
                 hooks: Sequence[Hook] = (), with_field: bool = False, field_every: int = 5) -> None:
        self.scenario = scenario
        self.seed = scenario.seed if seed is None else int(seed)
        if policy is None:
            policy = build_policy(scenario, self.seed)
        self.policy: Optional[Policy] = policy or None
        self.extra_hooks = list(hooks)
        self.with_field = with_field
        self.field_every = max(1, int(field_every))
        self.dt_s = float(scenario.sim.physics.control_dt_s)
        self.n_steps = int(round(scenario.duration_s / self.dt_s))
        self.goal = np.asarray(scenario.goal.position, float) if scenario.goal else None
        self.world: Optional[World] = None
        self.faults = None
        self.k = 0

    # ------------------------------------------------------------------ lifecycle
    def reset(self, seed: Optional[int] = None, reset_policy: bool = False) -> None:
        """A new world seeded by ``seed`` (default: the episode's), detector ``[seed, 1]``, faults
        ``[seed, 2]``; fresh metrics.  ``reset_policy`` also resets a policy built earlier."""
        if seed is not None:
            self.seed = int(seed)
        sc, seed = self.scenario, self.seed
        try:
            self.world = build_world(sc, seed)
        except SpawnError as exc:  # the file asks for a crowd that does not fit: bad input
            raise ScenarioError(f"{sc.source}: {exc.key}: {exc} (seed {seed})") from None
        self.detector = build_detector(sc, np.random.default_rng([seed, 1]))
        if reset_policy and self.policy is not None:
            self.policy.reset()
        self.meter = StepMeter(sc.metrics, self.goal, walls=[
            i for i, ob in enumerate(self.world.spec.obstacles) if ob.shape == "wall"])
        self.metrics = MetricsRecorder(
            config=sc.metrics, dt_s=self.dt_s, goal=self.goal,
            goal_tolerance_m=sc.goal.tolerance_m if sc.goal else 0.3,
            deadline_ms=sc.pipeline.deadline_ms, target_index=self.world.target_index,
            has_target=sc.target is not None,
        )
        self.evaluator = self.policy.make_evaluator() if self.policy is not None else None
        hooks: List[Hook] = []
        self.faults = None
        if sc.faults:
            from experiments.fault_injector import FaultInjector  # robustness runs only

            self.faults = FaultInjector(sc.faults, np.random.default_rng([seed, 2]),
                                        self.policy.stack if self.policy is not None else None,
                                        sc.source)
            hooks.append(self.faults)
        self.hooks = hooks + self.extra_hooks
        self.k = 0
        self.wall_s = 0.0
        self.peds_log: List[np.ndarray] = []

    @property
    def done(self) -> bool:
        return self.k >= self.n_steps or self.metrics.goal_reached

    # ------------------------------------------------------------------ the step's parts
    def observe(self) -> Observation:
        """Sense the world (pose estimate, scans, people detections) and run the hooks on it."""
        w = self.world
        truth = w.robot_truth()
        est = w.robot_estimate(truth)
        scans = tuple(w.scans(est))
        peds = w.pedestrians()
        people = (self.detector.step(truth.t_s, truth.pose, peds.positions, peds.active)
                  if self.detector is not None else PeopleDetections.empty(truth.t_s))
        gt = GroundTruthView(peds=peds, robot=truth, obstacles=w.spec.obstacles)
        obs = Observation(self.k, truth.t_s, truth, est, scans, people, peds, gt)
        for h in self.hooks:
            obs = h.on_observation(obs)
        return obs

    def decide(self, obs: Observation) -> Decision:
        """The policy's command for ``obs`` (timed: ``Decision.step_ms``), then the hooks."""
        with_field = self.with_field and obs.k % self.field_every == 0
        t0 = time.perf_counter()
        cmd, info = self.policy.step(obs, with_field=with_field)
        dec = Decision(cmd, info, (time.perf_counter() - t0) * 1e3)
        for h in self.hooks:
            h.on_decision(obs, dec)
        return dec

    def apply(self, v_mps: float, omega_radps: float) -> None:
        self.world.set_command(float(v_mps), float(omega_radps))

    def measure(self, truth: RobotState, peds: PedestrianTruth) -> Tuple[Contacts, StepMeasures]:
        """Contacts and the per-step measures (``experiments.metrics.StepMeter``) of the world
        now, whose robot and pedestrians are ``truth`` and ``peds``."""
        contacts = self.world.contacts()
        tv = peds.velocities[peds.target_index] if peds.target_index >= 0 else None
        m = self.meter.measure(truth.pose, peds.positions, peds.radii, peds.active,
                               peds.target_index, tv, contacts.pedestrians, contacts.obstacles,
                               robot_twist=truth.twist, ped_velocities=peds.velocities)
        return contacts, m

    def record(self, obs: Observation, decision: Decision) -> StepRecord:
        """Measure the step, add it to the metrics and the evaluator, run the ``on_step`` hooks."""
        contacts, m = self.measure(obs.truth, obs.peds)
        cmd, info = decision.command, decision.info
        w = self.world
        self.metrics.record(
            obs.t_s, obs.truth.pose, (cmd.v_mps, cmd.omega_radps), cmd.status.value, m,
            contacts.max_force_n, w.obstacle_clearance() if w.spec.obstacles else np.inf,
            decision.timings_ms, info.get("target_visible"),
        )
        if self.evaluator is not None:
            self.evaluator(info, obs.ground_truth)
        self.peds_log.append(obs.peds.positions)
        rec = StepRecord(obs, decision, contacts, m)
        for h in self.hooks:
            h.on_step(rec)
        return rec

    def advance(self, duration_s: Optional[float] = None) -> None:
        """The world advances one control period (or ``duration_s``) under the applied command."""
        self.world.advance(duration_s)
        self.k += 1

    def step(self) -> StepRecord:
        """One closed-loop control step: observe → decide → apply → record → advance."""
        t0 = time.perf_counter()
        obs = self.observe()
        dec = self.decide(obs)
        self.apply(dec.command.v_mps, dec.command.omega_radps)
        rec = self.record(obs, dec)
        self.advance()
        self.wall_s += time.perf_counter() - t0
        return rec

    def run(self, progress: Any = None) -> None:
        """Step until the duration is over or the goal is reached (``progress.update(1)`` each)."""
        while not self.done:
            self.step()
            if progress is not None:
                progress.update(1)

    # ------------------------------------------------------------------ results
    def summary(self, wall_s: Optional[float] = None) -> Dict[str, Any]:
        """The metrics.json dict of the steps run so far."""
        wall = self.wall_s if wall_s is None else wall_s
        m = self.metrics
        sim_time = len(m.t) * self.dt_s
        sc = self.scenario
        out = m.summary(sc.name, self.seed, sim_time / max(wall, 1e-9), wall)
        if self.evaluator is not None:
            out["detection"] = self.evaluator.summary()
        out["min_clearance_by_class_m"] = m.clearance_by_class(self.world.pedestrian_classes)
        out["pedestrian_path_efficiency"] = path_efficiency_summary(self.peds_log, self.world.n_peds)
        out["social"].update(self.group_intrusion())
        out["pipeline"] = self.policy.describe() if self.policy is not None else {}
        if self.faults is not None:
            out["faults"] = self.faults.summary()
        if sc.metrics.counterfactual:
            from experiments.counterfactual import counterfactual_summary

            out["counterfactual"] = counterfactual_summary(sc, self.seed, np.asarray(self.peds_log))
        return out

    def group_intrusion(self) -> Dict[str, Any]:
        """``social.group_intrusion_s`` / ``group_intrusions`` of the steps run so far: the robot's
        footprint inside a crowd group's space (``experiments.social_metrics``)."""
        gid = np.full(self.world.n_peds, -1, np.int64)
        for mdl in self.world.models:
            groups = getattr(mdl, "groups", None)  # the social-force crowd's group ids
            if groups is not None and np.any(groups >= 0):
                gid[np.asarray(mdl.indices)] = np.where(groups >= 0, groups + gid.max() + 1, -1)
        steps = min(len(self.peds_log), len(self.metrics.pose))
        n_groups = int(gid.max()) + 1 if gid.size else 0  # a world without people has no group
        inside = np.zeros((steps, n_groups), bool)
        if n_groups:
            for t in range(steps):
                centres, radii = group_discs(self.peds_log[t], gid)
                present = np.isfinite(radii)
                d = capsule_point_distance(self.metrics.pose[t], centres[present])
                inside[t, present] = d < radii[present] + FOOTPRINT_RADIUS_M
        return group_intrusion_summary(inside, self.dt_s)


def path_efficiency_summary(peds_per_step: list, n_peds: int) -> Dict[str, Any]:
    """The pedestrians' own straight-line / travelled distance (tracks of ≥ 0.5 m;
    ``sim.crowd.metrics.path_efficiency``): mean, min and the number of tracks."""
    from sim.crowd.metrics import path_efficiency

    peds = np.asarray(peds_per_step, dtype=float).reshape(len(peds_per_step), n_peds, 2)
    eff = path_efficiency(peds) if n_peds and len(peds) > 1 else np.zeros(0)
    eff = eff[np.isfinite(eff)]
    return {
        "mean": float(eff.mean()) if eff.size else None,
        "min": float(eff.min()) if eff.size else None,
        "tracks": int(eff.size),
    }

