"""Target choice (Alg 13): acquisition, robustness to false positives, re-acquisition after occlusion."""

import numpy as np
import pytest

from pipeline.perception import Perception, PerceptionConfig
from pipeline.perception.target_choice import thesis_target_choice
from pipeline.types import PeopleDetections
from tests.unit.perception_synth import people, robot_at, synth_scans

DT = 0.05
POSE = (0.0, 0.0, 0.0)
OTHERS = np.array([[-1.5, 1.0], [0.5, -2.0], [-1.0, -1.5]])


def _target_pos(t):
    return np.array([1.5 + 0.0 * t, -1.2 + 0.5 * t])


def _run(per, n_frames, occluded=lambda k: False, people_fn=None, seed=0):
    rng = np.random.default_rng(seed)
    log = []
    for k in range(n_frames):
        t = k * DT
        tp = _target_pos(t)
        centers = OTHERS if occluded(k) else np.concatenate([tp[None], OTHERS])
        scans = synth_scans(POSE, centers, 0.25, n_beams=360, t_s=t, noise_sigma_m=0.01, rng=rng)
        ppl = people_fn(k, tp, rng) if people_fn else None
        out = per.step(scans, robot_at(POSE, t), ppl, t)
        log.append((out, tp))
    return log


def test_initial_hint_selects_the_nearest_track_and_excludes_it_from_obstacles():
    per = Perception(PerceptionConfig(initial_target_hint=(1.4, -1.1)))
    out, tp = _run(per, 10)[-1]
    assert out.target.acquired and out.target.visible
    assert np.hypot(*(out.target.position - tp)) < 0.05
    assert out.status == "ok"
    assert out.target.track_id not in out.obstacles.track_id.tolist()
    assert len(out.obstacles) == 3
    assert out.target.track_id in out.tracks.track_id.tolist()


def test_target_survives_a_one_second_occlusion():
    per = Perception(PerceptionConfig(initial_target_hint=tuple(_target_pos(0.0))))
    occl = range(20, 40)  # 1 s at 20 Hz
    log = _run(per, 70, occluded=lambda k: k in occl)
    before = log[19][0].target
    assert before.visible
    for k in occl:
        out, tp = log[k]
        assert not out.target.visible
        assert out.status in ("target_occluded", "target_lost")
        assert np.isfinite(out.target.position).all()
        # The prediction stays near the hidden person.
        assert np.hypot(*(out.target.position - tp)) < 0.5
    for out, tp in log[45:]:
        assert out.target.visible and out.status == "ok"
        assert np.hypot(*(out.target.position - tp)) < 0.1


def test_burst_of_false_positives_does_not_steal_the_target():
    def ppl(k, tp, rng):
        pos = [tp + rng.normal(0, 0.05, 2)]
        if 15 <= k < 35:  # 1 s burst of 15 false positives, some on other people
            pos += list(rng.uniform(-3, 3, (12, 2))) + list(OTHERS)
        return people(np.array(pos), k * DT)

    per = Perception(PerceptionConfig(initial_target_hint=tuple(_target_pos(0.0))))
    log = _run(per, 50, people_fn=ppl)
    tid = log[10][0].target.track_id
    assert tid >= 0
    for out, tp in log[10:]:
        assert out.target.track_id == tid
        assert np.hypot(*(out.target.position - tp)) < 0.1


def test_without_hint_the_target_is_the_track_the_people_detector_confirms():
    def ppl(k, tp, rng):
        fps = rng.uniform(-3, 3, (3, 2))  # fresh false positives every frame
        return people(np.concatenate([tp[None] + rng.normal(0, 0.05, (1, 2)), fps]), k * DT)

    per = Perception(PerceptionConfig())
    log = _run(per, 20, people_fn=ppl, seed=3)
    assert not log[0][0].target.acquired and log[0][0].status == "no_target"
    out, tp = log[-1]
    assert out.target.acquired
    assert np.hypot(*(out.target.position - tp)) < 0.1


def test_thesis_rule_picks_minimum_distance_label():
    tracks = np.array([[0.0, 0.0], [2.0, 0.0]])
    assert thesis_target_choice(tracks, np.array([7, 9]), np.array([[2.1, 0.0], [5.0, 5.0]])) == 9
    assert thesis_target_choice(tracks, np.array([7, 9]), np.zeros((0, 2))) == -1


def test_reset_with_a_new_hint_reacquires():
    per = Perception(PerceptionConfig(initial_target_hint=(1.5, -1.2)))
    _run(per, 10)
    per.reset(initial_target_hint=tuple(OTHERS[0]))
    out, _ = _run(per, 10)[-1]
    assert np.hypot(*(out.target.position - OTHERS[0])) < 0.05


def test_hint_search_radius_grows_while_the_target_is_out_of_range():
    """The target starts 4 m away (beyond analysis_rad) and walks into range, away from the hint."""
    per = Perception(PerceptionConfig(initial_target_hint=(4.0, 0.0)))
    rng = np.random.default_rng(0)
    out = None
    for k in range(60):
        t = k * DT
        tp = np.array([4.0 - 0.8 * t, 0.6 * t])
        scans = synth_scans(POSE, np.concatenate([tp[None], OTHERS]), 0.25, t_s=t, noise_sigma_m=0.01, rng=rng)
        out = per.step(scans, robot_at(POSE, t), None, t)
    assert out.target.acquired and out.target.visible
    assert np.hypot(*(out.target.position - tp)) < 0.1


def test_lost_target_prediction_is_not_extrapolated_twice():
    """After the track dies the prediction continues from the coasted estimate, not from the
    last sighting plus the whole time since (which would double the coasting displacement)."""
    from pipeline.perception.target_choice import TargetChooser
    from pipeline.perception.tracking import TrackSet

    def ts(pos, misses):
        n = len(pos)
        return TrackSet(track_id=np.arange(n), position=np.asarray(pos, float).reshape(-1, 2),
                        velocity=np.tile([1.0, 0.0], (n, 1)), axes_m=np.full((n, 2), 0.25),
                        angle_rad=np.zeros(n), hits=np.full(n, 5), misses=np.full(n, misses),
                        confirmed=np.ones(n, bool), updated=np.full(n, misses == 0))

    ch = TargetChooser()
    ch.reset((0.0, 0.0))
    tgt, st = ch.step(ts([[0.0, 0.0]], 0), None, 0.0)
    assert st == "ok"
    tgt, st = ch.step(ts([[0.5, 0.0]], 10), None, 0.5)  # coasted 0.5 s at 1 m/s
    assert st == "coasting"
    empty = ts(np.zeros((0, 2)), 0)
    tgt, st = ch.step(empty, None, 0.6)
    assert st == "target_lost"
    assert tgt.position[0] == pytest.approx(0.6, abs=1e-9)
    tgt, st = ch.step(empty, None, float("nan"))
    assert np.isfinite(tgt.position).all()


# --------------------------------------------------------------- re-acquisition vs ID switch
def _tracks(rows):
    """TrackSet from (id, x, y, vx, vy) rows, all confirmed and updated this step."""
    from pipeline.perception.tracking import TrackSet

    a = np.asarray(rows, float).reshape(-1, 5)
    n = a.shape[0]
    return TrackSet(track_id=a[:, 0].astype(np.int64), position=a[:, 1:3].copy(),
                    velocity=a[:, 3:5].copy(), axes_m=np.full((n, 2), 0.25),
                    angle_rad=np.zeros(n), hits=np.full(n, 10), misses=np.zeros(n, np.int64),
                    confirmed=np.ones(n, bool), updated=np.ones(n, bool))


def _chooser(**kw):
    from pipeline.perception.target_choice import TargetChoiceConfig, TargetChooser

    return TargetChooser(TargetChoiceConfig(initial_target_hint=(0.0, 0.0), **kw))


def _seen(ch, t_end, others=()):
    """The target (id 0) walks +x at 0.5 m/s from the origin until ``t_end``, with ``others``
    (functions t -> (id, x, y, vx, vy)) visible at the same time."""
    for k in range(int(round(t_end / DT))):
        t = k * DT
        tgt, st = ch.step(_tracks([(0, 0.5 * t, 0.0, 0.5, 0.0)] + [f(t) for f in others]), None, t)
    assert st == "ok" and tgt.track_id == 0
    return int(round(t_end / DT))


def _ppl(pos, t):
    return people(np.asarray(pos, float).reshape(-1, 2), t)


def test_bystander_seen_together_with_the_target_is_never_taken_for_it():
    """A bystander seen beside the target walks *exactly* where the lost target should be, at its
    velocity, confirmed by the people detector: still not the target (two people at once)."""
    ch = _chooser()
    by = lambda t: (7, 0.5 * t, 1.0 - 0.5 * min(t, 2.0), 0.5, 0.0)  # noqa: E731
    k0 = _seen(ch, 2.0, [by])
    for k in range(k0, k0 + 100):  # 5 s lost, then the search around the prediction
        t = k * DT
        b = by(t)
        tgt, st = ch.step(_tracks([b]), _ppl([b[1:3]], t), t)
        assert not tgt.visible and tgt.track_id != 7
    assert st in ("target_lost", "searching")


def test_track_crossing_the_prediction_at_an_angle_is_not_adopted():
    """A new track appears during the loss right at the predicted position but walks across the
    target's heading (the thesis Alg 13 rule, and the old nearest-track rule, would take it)."""
    ch = _chooser()
    k0 = _seen(ch, 2.0)
    for k in range(k0, k0 + 40):
        t = k * DT
        pred_x = 0.5 * min(t, 2.0 + 1.5)
        row = (5, pred_x + 0.2, -1.0 + 0.6 * (t - 2.0), 0.0, 0.6)
        tgt, st = ch.step(_tracks([row]), _ppl([row[1:3]], t), t)
        assert st == "target_lost" and not tgt.visible


def test_returning_target_is_adopted_after_consistent_people_confirmations():
    ch = _chooser(reacquire_confirm_detections=3)
    k0 = _seen(ch, 2.0)
    for k in range(k0, k0 + 10):  # 0.5 s: nothing
        ch.step(_tracks([]), _ppl(np.zeros((0, 2)), k * DT), k * DT)
    got = None
    for k in range(k0 + 10, k0 + 30):
        t = k * DT
        row = (9, 0.5 * t + 0.1, 0.05, 0.5, 0.0)  # the same person, a new track id
        fresh = k % 2 == 0  # 10 Hz detector, 20 Hz perception
        p = PeopleDetections(t, positions=np.array([row[1:3]]), fresh=fresh)
        tgt, st = ch.step(_tracks([row]), p, t)
        if tgt.visible and got is None:
            got = k - (k0 + 10)
            assert st == "ok" and tgt.track_id == 9
    assert got is not None and 4 <= got <= 7  # three fresh frames, not the first one


def test_the_same_track_id_coming_back_is_resumed_at_once():
    ch = _chooser()
    k0 = _seen(ch, 2.0)
    tgt, st = ch.step(_tracks([]), None, k0 * DT)
    assert st == "target_lost"
    t = (k0 + 1) * DT
    tgt, st = ch.step(_tracks([(0, 0.5 * t, 0.0, 0.5, 0.0)]), None, t)
    assert st == "ok" and tgt.visible and tgt.track_id == 0


def test_track_moving_differently_during_the_loss_is_not_the_returning_target():
    """A track born during the loss, far away and walking the other way for 1 s, then (by chance)
    consistent with the prediction: a bystander visible all along, not the target."""
    ch = _chooser()
    k0 = _seen(ch, 2.0)
    for k in range(k0, k0 + 60):
        t = k * DT
        if k < k0 + 20:
            row = (4, 3.0 - 0.5 * (t - 2.0), 2.0, -0.5, 0.0)  # elsewhere, walking -x
        else:
            row = (4, 0.5 * min(t, 3.5), 0.1, 0.5, 0.0)  # on the prediction, walking +x
        tgt, st = ch.step(_tracks([row]), _ppl([row[1:3]], t), t)
        assert not tgt.visible and st == "target_lost"


def test_reacquisition_config_is_validated():
    from pipeline.perception.target_choice import TargetChoiceConfig

    with pytest.raises(ValueError, match="reacquire_confirm_detections"):
        TargetChoiceConfig(reacquire_confirm_detections=0)
    with pytest.raises(ValueError, match="max_heading_change_rad"):
        TargetChoiceConfig(max_heading_change_rad=float("nan"))
