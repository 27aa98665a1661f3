"""Target choice among the tracked obstacles from the 10 Hz people detections (thesis Alg 13, §8.2), robust to false positives, with re-acquisition after occlusion."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Optional, Tuple

import numpy as np

from pipeline.perception.tracking import TrackSet
from pipeline.types import WORLD_RANGE, PeopleDetections, Target

__all__ = ["TargetChoiceConfig", "TargetChooser", "thesis_target_choice"]

_LOG = logging.getLogger(__name__)


def thesis_target_choice(
    track_centers: np.ndarray, track_ids: np.ndarray, people: np.ndarray
) -> int:
    """Alg 13 lines 7–9: the label of the track at minimum distance from any people detection.

    Returns -1 when there is no track or no detection.
    """
    tc = np.asarray(track_centers, float).reshape(-1, 2)
    pp = np.asarray(people, float).reshape(-1, 2)
    if tc.shape[0] == 0 or pp.shape[0] == 0:
        return -1
    d = np.hypot(tc[:, None, 0] - pp[None, :, 0], tc[:, None, 1] - pp[None, :, 1])
    i = int(np.unravel_index(np.argmin(d), d.shape)[0])
    return int(track_ids[i])


@dataclass(frozen=True)
class TargetChoiceConfig:
    """Target acquisition and re-acquisition.

    With ``initial_target_hint`` (world xy) the target is the confirmed track nearest to it
    within ``hint_radius_m`` (growing by ``search_speed_mps`` while nothing is found, up to
    ``max_reacquire_radius_m``: the target may walk before it enters the analysis radius).  Without a hint we use Alg 13 (the track closest to a people
    detection) made robust to the detector's false positives: a track must be within
    ``people_match_radius_m`` of a fresh people detection in ``confirm_detections`` detector
    frames before it is chosen (``robust=False`` gives the literal Alg 13: first frame, minimum
    distance).  Once acquired the people detections are not used any more, so bursts of false
    positives cannot steal the target.  When the target's track dies (Alg 13 line 13) we do not
    reset at once: its position is predicted at constant velocity (for at most
    ``predict_horizon_s``) and the nearest confirmed track within ``reacquire_radius_m`` (+
    ``search_speed_mps`` × time lost, capped at ``max_reacquire_radius_m``) becomes the target;
    after ``lost_timeout_s`` we fall back to acquisition around the last estimate (the Target's
    ``track_id`` is then -1 again: there is no target to follow until re-acquired).

    Re-acquisition while lost is guarded against ID switches onto bystanders (Alg 13 line 13
    made robust):

    * the same track id, if the tracker brings it back, is resumed at once;
    * another track is a *candidate* only if it is consistent with the constant-velocity
      prediction in position (the growing radius above) and in velocity: ``|v - v_target|`` within
      ``reacquire_velocity_gate_mps`` + ``velocity_gate_growth_mps2`` × time lost (capped at
      ``max_velocity_gate_mps``) and, when both move faster than ``heading_min_speed_mps``, a
      heading change of at most ``max_heading_change_rad``;
    * a candidate becomes the target after ``reacquire_confirm_detections`` fresh people-detector
      frames with a detection within ``people_match_radius_m`` of it while consistent (any
      inconsistent step restarts the count); with no people detector in the loop (``people``
      always None) ``reacquire_confirm_steps`` consistent perception steps are required instead;
    * a track that was updated at the same step as the *seen* target, at least
      ``coexist_separation_m`` from it, in ``coexist_min_steps`` steps is another person (two
      people at once) and is never taken for the target, not even after ``lost_timeout_s``;
    * a track that was present during the loss but inconsistent with the prediction for more than
      ``max_inconsistent_steps`` perception steps (a bystander visible all along, moving
      differently) is not taken for the returning target either, not even by the search after
      ``lost_timeout_s`` (which may only pick tracks not known to be someone else).
    """

    initial_target_hint: Optional[Tuple[float, float]] = field(
        default=None,
        metadata={
            "range": WORLD_RANGE,
            "derived": "pipeline.perception.initial_target_hint",
            "doc": "world x, y near which the target is first looked for (set by the perception "
            "config's initial_target_hint)",
        },
    )
    hint_radius_m: float = field(
        default=1.0,
        metadata={
            "doc": "with a hint: the nearest confirmed track within this of it becomes the target (m)",
            "range": "(0, 100]",
        },
    )
    people_match_radius_m: float = field(
        default=0.5,
        metadata={"doc": "a track matches a people detection within this (m)", "range": "(0, 10]"},
    )
    confirm_detections: int = field(
        default=3,
        metadata={
            "doc": "without a hint: detector frames a track must match a fresh detection in before it is chosen",
            "range": "[1, 1000]",
        },
    )
    robust: bool = field(
        default=True,
        metadata={
            "doc": "require confirm_detections matches (false: the literal Alg. 13, first frame, minimum distance)"
        },
    )
    reacquire_radius_m: float = field(
        default=0.7,
        metadata={
            "doc": "after the target's track dies: tracks within this of its predicted position may take over (m)",
            "range": "[0, 100]",
        },
    )
    search_speed_mps: float = field(
        default=0.8,
        metadata={
            "doc": "the search radius grows by this × the time nothing was found (m/s)",
            "range": "[0, 100]",
        },
    )
    max_reacquire_radius_m: float = field(
        default=2.0,
        metadata={"doc": "the search radius never exceeds this (m)", "range": "[0, 1000]"},
    )
    predict_horizon_s: float = field(
        default=1.5,
        metadata={
            "doc": "a lost target's position is predicted at constant velocity for at most this long (s)",
            "range": "[0, 100]",
        },
    )
    lost_timeout_s: float = field(
        default=5.0,
        metadata={
            "doc": "after this long lost, acquisition starts again around the last estimate (s)",
            "range": "[0, 10000]",
        },
    )
    default_radius_m: float = field(
        default=0.3,
        metadata={"doc": "target radius used until a track gives one (m)", "range": "(0, 5]"},
    )
    reacquire_velocity_gate_mps: float = field(
        default=0.45,
        metadata={
            "doc": "a candidate's velocity must be within this of the lost target's (m/s)",
            "range": "[0, 100]",
        },
    )
    velocity_gate_growth_mps2: float = field(
        default=0.15,
        metadata={
            "doc": "the velocity gate grows by this × the time lost (m/s²)",
            "range": "[0, 100]",
        },
    )
    max_velocity_gate_mps: float = field(
        default=0.9,
        metadata={"doc": "the velocity gate never exceeds this (m/s)", "range": "[0, 100]"},
    )
    heading_min_speed_mps: float = field(
        default=0.25,
        metadata={
            "doc": "the heading test applies when both move faster than this (m/s)",
            "range": "[0, 100]",
        },
    )
    max_heading_change_rad: float = field(
        default=1.05,
        metadata={
            "doc": "a candidate's heading may differ from the lost target's by at most this (rad)",
            "range": "[0, 6.3]",
        },
    )
    reacquire_confirm_detections: int = field(
        default=3,
        metadata={
            "doc": "detector frames a candidate must match a fresh detection in, while consistent, to become the target",
            "range": "[1, 1000]",
        },
    )
    reacquire_confirm_steps: int = field(
        default=3,
        metadata={
            "doc": "without people detections: consistent perception steps a candidate needs to become the target",
            "range": "[1, 1000]",
        },
    )
    coexist_separation_m: float = field(
        default=0.35,
        metadata={
            "doc": "a track updated with the seen target at least this far from it is another person (m)",
            "range": "[0, 100]",
        },
    )
    coexist_min_steps: int = field(
        default=4,
        metadata={
            "doc": "steps of such coexistence after which a track is never taken for the target",
            "range": "[0, 10000]",
        },
    )
    max_inconsistent_steps: int = field(
        default=10,
        metadata={
            "doc": "a track inconsistent with the prediction for more steps while the target was lost is a bystander",
            "range": "[0, 10000]",
        },
    )

    def __post_init__(self) -> None:
        for name in (
            "reacquire_confirm_detections",
            "reacquire_confirm_steps",
            "coexist_min_steps",
            "max_inconsistent_steps",
            "confirm_detections",
        ):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: must be >= 1")
        for name in (
            "reacquire_velocity_gate_mps",
            "max_velocity_gate_mps",
            "heading_min_speed_mps",
            "max_heading_change_rad",
            "velocity_gate_growth_mps2",
            "coexist_separation_m",
        ):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be finite and >= 0")


class TargetChooser:
    """Stateful target selector; ``step`` is called once per perception step."""

    def __init__(self, config: TargetChoiceConfig = TargetChoiceConfig()):
        self.config = config
        self.reset(config.initial_target_hint)

    def reset(self, initial_target_hint=None) -> None:
        hint = initial_target_hint
        self._hint = None
        if hint is not None:
            h = np.asarray(hint, float).reshape(-1)
            if h.shape[0] == 2 and np.isfinite(h).all():
                self._hint = h
        self._mode = "searching"
        self._track_id = -1
        self._ever_id = -1
        self._pos = self._hint.copy() if self._hint is not None else np.zeros(2)
        self._vel = np.zeros(2)
        self._radius = self.config.default_radius_m
        self._t_seen = 0.0
        self._t_pos = 0.0
        self._t_now = 0.0
        self._support: dict = {}
        self._hint_radius = self.config.hint_radius_m
        self._t_search: Optional[float] = None
        self._others: dict = {}  # track id -> steps updated together with the seen target
        self._cand: dict = {}  # while lost: track id -> [consistent confirmations, inconsistent steps]
        self._suspects: set = set()  # track ids inconsistent with the lost target (see _reacquire)
        self._have_people = False  # a people detector is in the loop

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def track_id(self) -> int:
        return self._track_id

    def _acquire(self, tracks: TrackSet, t_s: float, people: Optional[PeopleDetections]) -> int:
        cfg = self.config
        conf = np.nonzero(tracks.confirmed & (tracks.misses == 0))[0]
        conf = np.array([j for j in conf if not self._is_other(tracks.track_id[j])], dtype=np.int64)
        if conf.size == 0:  # (people seen together with the lost target are never taken for it)
            return -1
        pos = tracks.position[conf]
        if self._hint is not None:
            if self._t_search is None and np.isfinite(t_s):
                self._t_search = t_s
            waited = (
                t_s - self._t_search if self._t_search is not None and np.isfinite(t_s) else 0.0
            )
            radius = min(
                self._hint_radius + cfg.search_speed_mps * max(waited, 0.0),
                max(self._hint_radius, cfg.max_reacquire_radius_m),
            )
            d = np.hypot(pos[:, 0] - self._hint[0], pos[:, 1] - self._hint[1])
            i = int(np.argmin(d))
            return int(tracks.track_id[conf[i]]) if d[i] <= radius else -1
        if people is None or len(people) == 0 or not people.fresh:
            return -1
        pp = people.positions[np.isfinite(people.positions).all(axis=1)]
        if pp.shape[0] == 0:
            return -1
        if not cfg.robust:
            return thesis_target_choice(pos, tracks.track_id[conf], pp)
        d = np.hypot(pos[:, None, 0] - pp[None, :, 0], pos[:, None, 1] - pp[None, :, 1]).min(axis=1)
        alive = set(int(i) for i in tracks.track_id)
        self._support = {k: v for k, v in self._support.items() if k in alive}
        for tid, dist in zip(tracks.track_id[conf], d):
            if dist <= cfg.people_match_radius_m:
                s, best = self._support.get(int(tid), (0, np.inf))
                self._support[int(tid)] = (s + 1, min(best, float(dist)))
        ready = [
            (s, -b, tid) for tid, (s, b) in self._support.items() if s >= cfg.confirm_detections
        ]
        if not ready:
            return -1
        return int(max(ready)[2])

    def step(
        self, tracks: TrackSet, people: Optional[PeopleDetections], t_s: float
    ) -> Tuple[Target, str]:
        """Update the choice; returns the ``Target`` and a status ("ok", "coasting",
        "target_lost", "searching")."""
        if t_s is not None and np.isfinite(t_s):
            self._t_now = float(t_s)
        t = self._t_now  # a NaN clock is replaced by the last finite one
        if people is not None:
            self._have_people = True
        cfg = self.config
        ids = tracks.track_id
        alive = set(int(i) for i in ids)
        self._others = {k: v for k, v in self._others.items() if k in alive}
        self._suspects &= alive
        if self._mode == "lost" and (ids == self._track_id).any():
            self._mode = "tracking"  # the tracker brought the same track back: prefer it
        if self._mode == "tracking":
            idx = np.nonzero(ids == self._track_id)[0]
            if idx.size == 0:
                self._mode = "lost"  # Alg 13 line 13: the target's track died
                self._cand = {}
            else:
                i = int(idx[0])
                self._pos = tracks.position[i].copy()
                self._vel = tracks.velocity[i].copy()
                self._t_pos = t
                ax = tracks.axes_m[i]
                self._radius = float(np.max(ax)) if np.isfinite(ax).all() else cfg.default_radius_m
                if tracks.misses[i] == 0:
                    self._t_seen = t
                    self._note_others(tracks, i)
                    return self._target(t, self._pos, True, 1.0), "ok"
                conf = max(0.0, 1.0 - tracks.misses[i] / 20.0)
                return self._target(t, self._pos, False, conf), "coasting"
        if self._mode == "lost":
            dt_lost = max(t - self._t_seen, 0.0)
            dt_pred = min(
                max(t - self._t_pos, 0.0),
                max(cfg.predict_horizon_s - (self._t_pos - self._t_seen), 0.0),
            )
            pred = self._pos + self._vel * dt_pred
            if dt_lost > cfg.lost_timeout_s:
                self._mode = "searching"
                self._hint = pred
                self._hint_radius = cfg.max_reacquire_radius_m
                self._t_search = None
                self._track_id = -1
                self._suspects = {
                    k for k, (_, bad) in self._cand.items() if bad > cfg.max_inconsistent_steps
                }
                self._cand = {}
            else:
                tid = self._reacquire(tracks, people, pred, dt_lost)
                if tid >= 0:
                    self._track_id = tid
                    self._mode = "tracking"
                    self._cand = {}
                    return self.step(tracks, None, t)
                conf = 0.5 * max(0.0, 1.0 - dt_lost / cfg.lost_timeout_s)
                return self._target(t, pred, False, conf), "target_lost"
        # Searching.
        tid = self._acquire(tracks, t, people)
        if tid >= 0:
            self._track_id = tid
            self._ever_id = tid
            self._mode = "tracking"
            self._support = {}
            self._suspects = set()
            return self.step(tracks, None, t)
        return self._target(t, self._pos, False, 0.0, moving=False), "searching"

    def _note_others(self, tracks: TrackSet, i: int) -> None:
        """Count the tracks seen at the same step as the (seen) target ``i``, apart from it:
        two people at once, so none of them can be the target when its track dies."""
        sep = self.config.coexist_separation_m
        p = tracks.position[i]
        both = tracks.confirmed & (tracks.misses == 0) & (tracks.track_id != self._track_id)
        for j in np.nonzero(both)[0]:
            if (
                np.all(np.isfinite(tracks.position[j]))
                and np.hypot(*(tracks.position[j] - p)) >= sep
            ):
                k = int(tracks.track_id[j])
                self._others[k] = self._others.get(k, 0) + 1

    def _is_other(self, tid: int) -> bool:
        """Known not to be the target: seen together with it, or (in the search after
        ``lost_timeout_s``) inconsistent with it during the loss."""
        tid = int(tid)
        return self._others.get(tid, 0) >= self.config.coexist_min_steps or tid in self._suspects

    def _reacquire(
        self, tracks: TrackSet, people: Optional[PeopleDetections], pred: np.ndarray, dt_lost: float
    ) -> int:
        """While lost: the id of a *different* track confirmed as the returning target, or -1.

        Gating on the constant-velocity prediction (position and velocity, both with an
        uncertainty growing with the time lost), several consistent confirmations, and no
        bystander that was seen together with the target or moving differently during the loss.
        """
        cfg = self.config
        ids = tracks.track_id
        alive = set(int(i) for i in ids)
        self._cand = {k: v for k, v in self._cand.items() if k in alive}
        cand = np.nonzero(tracks.confirmed & (tracks.misses == 0))[0]
        if cand.size == 0:
            return -1
        r_pos = min(
            cfg.reacquire_radius_m + cfg.search_speed_mps * dt_lost, cfg.max_reacquire_radius_m
        )
        r_vel = min(
            cfg.reacquire_velocity_gate_mps + cfg.velocity_gate_growth_mps2 * dt_lost,
            max(cfg.max_velocity_gate_mps, cfg.reacquire_velocity_gate_mps),
        )
        v0 = np.where(np.isfinite(self._vel), self._vel, 0.0)
        s0 = float(np.hypot(*v0))
        pos, vel = tracks.position[cand], tracks.velocity[cand]
        d_pos = np.hypot(pos[:, 0] - pred[0], pos[:, 1] - pred[1])
        d_vel = np.hypot(vel[:, 0] - v0[0], vel[:, 1] - v0[1])
        s = np.hypot(vel[:, 0], vel[:, 1])
        cos = (vel @ v0) / np.maximum(s * s0, 1e-12)
        turned = (
            (s >= cfg.heading_min_speed_mps)
            & (s0 >= cfg.heading_min_speed_mps)
            & (cos < np.cos(cfg.max_heading_change_rad))
        )
        consistent = (d_pos <= r_pos) & (d_vel <= r_vel) & ~turned
        consistent &= np.isfinite(d_pos) & np.isfinite(d_vel)
        fresh_people = None
        if people is not None and people.fresh and len(people):
            pp = people.positions[np.isfinite(people.positions).all(axis=1)]
            fresh_people = pp if pp.shape[0] else None
        need = (
            cfg.reacquire_confirm_detections if self._have_people else cfg.reacquire_confirm_steps
        )
        best, best_cost = -1, np.inf
        for k, j in enumerate(cand):
            tid = int(ids[j])
            if self._is_other(tid):
                continue
            rec = self._cand.setdefault(tid, [0, 0])
            if not consistent[k]:
                rec[0] = 0
                rec[1] += 1
                continue
            if rec[1] > cfg.max_inconsistent_steps:
                continue  # seen elsewhere / moving differently during the loss: someone else
            if not self._have_people:
                rec[0] += 1
            elif (
                fresh_people is not None
                and np.min(np.hypot(fresh_people[:, 0] - pos[k, 0], fresh_people[:, 1] - pos[k, 1]))
                <= cfg.people_match_radius_m
            ):
                rec[0] += 1
            if rec[0] >= need:
                cost = d_pos[k] / max(r_pos, 1e-9) + d_vel[k] / max(r_vel, 1e-9)
                if cost < best_cost:
                    best, best_cost = tid, cost
        return best

    def _target(self, t_s: float, pos, visible: bool, conf: float, moving: bool = True) -> Target:
        pos = np.where(np.isfinite(pos), pos, 0.0)
        vel = np.where(np.isfinite(self._vel), self._vel, 0.0) if moving else np.zeros(2)
        return Target(
            position=pos,
            velocity=vel,
            track_id=self._track_id,
            confidence=conf,
            visible=visible,
            radius_m=self._radius if np.isfinite(self._radius) else self.config.default_radius_m,
            t_s=t_s,
        )
