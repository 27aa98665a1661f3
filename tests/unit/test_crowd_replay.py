"""ETH/UCY replay: positions, absence, slot reuse, crop, replaced pedestrian."""

from __future__ import annotations


import numpy as np
import pytest

from sim.crowd.replay import DATA_DIR, ReplayMotion
from sim.pedestrians import CrowdContext

DATA = DATA_DIR


def _ctx(t_end, dt=0.01):
    z = np.zeros((0, 2))
    return CrowdContext(t_s=t_end - dt, dt_s=dt, positions=z, velocities=z, radii=np.zeros(0),
                        robot_pose=np.zeros(3), robot_velocity=np.zeros(2),
                        robot_segment=np.zeros((2, 2)), robot_radius_m=0.4, robot_visible=True)


@pytest.fixture
def toy(tmp_path):
    # Person 1: frames 0..40; person 2: frames 50..80 (can reuse person 1's slot);
    # person 3: frames 0..20 and again 60..70 after a gap (two tracks).
    rows = [(f, 1, 0.1 * f, 0.0) for f in range(0, 50, 10)]
    rows += [(f, 2, 5.0, 0.02 * f) for f in range(50, 90, 10)]
    rows += [(f, 3, -1.0, -1.0 - 0.01 * f) for f in (0, 10, 20, 60, 70)]
    p = tmp_path / "toy.txt"
    np.savetxt(p, np.array(rows, dtype=float), delimiter="\t")
    return p


def test_toy_file_is_replayed_exactly_with_linear_interpolation(toy):
    m = ReplayMotion(None, toy)
    assert m.dt_row_s == 0.4
    assert m.n_slots == 2  # three people, at most two at a time
    pos, vel = m.step(_ctx(0.6))  # frame 15: person 1 at x = 1.5 moving at 1 m/s / 0.4 s
    ids = m.ground_truth_ids()
    i1 = int(np.flatnonzero(ids == 1)[0])
    np.testing.assert_allclose(pos[i1], [1.5, 0.0], atol=1e-9)
    np.testing.assert_allclose(vel[i1], [1.0 / 0.4, 0.0], atol=1e-9)
    # Frame 45: person 1 gone, person 2 not yet there, person 3 in its gap: nobody.
    pos, _ = m.step(_ctx(1.8))
    assert np.all(np.isnan(pos)) and np.all(m.ground_truth_ids() == -1)
    # Frame 60: persons 2 and 3 share the two bodies.
    pos, _ = m.step(_ctx(2.4))
    assert sorted(m.ground_truth_ids().tolist()) == [2, 3]


def test_replay_reproduces_file_positions_within_1_cm():
    a = np.loadtxt(DATA / "zara1.txt")
    m = ReplayMotion(np.arange(100, 120), DATA / "zara1.txt")
    assert m.n_slots == 20  # README: at most 20 people in one frame
    rng = np.random.default_rng(0)
    frames = np.unique(a[:, 0])
    for f in rng.choice(frames, 60, replace=False):
        t = (f - a[:, 0].min()) / 10 * 0.4
        pos, _ = m.step(_ctx(t))
        ids = m.ground_truth_ids()
        rows = a[a[:, 0] == f]
        present = ids >= 0
        assert present.sum() <= len(rows)
        assert present.sum() >= len(rows) - 2  # only one-row tracks are left out
        for slot in np.flatnonzero(present):
            ref = rows[rows[:, 1] == ids[slot], 2:4]
            assert ref.shape == (1, 2)
            assert np.linalg.norm(pos[slot] - ref[0]) < 0.01
        assert np.all(np.isnan(pos[~present]))


def test_eth_uses_the_physical_row_period():
    m = ReplayMotion(None, DATA / "eth.txt")
    assert m.dt_row_s == pytest.approx(10 / 15)


def test_crop_shift_cap_and_time_offset():
    crop = (4.0, 3.0, 10.0, 9.0)
    m = ReplayMotion(None, DATA / "zara1.txt", time_offset_s=20.0, crop=crop,
                     origin_shift=(-7.0, -6.0), max_pedestrians=6)
    assert m.n_slots <= 6
    assert m.n_dropped > 0
    assert m.initial_positions().shape == (m.n_slots, 2)
    for k in range(200):
        pos, _ = m.step(_ctx(0.5 * (k + 1)))
        ok = np.all(np.isfinite(pos), axis=1)
        assert np.all(np.abs(pos[ok]) <= 3.0 + 1e-9)


def test_replaced_pedestrian_is_exposed_and_not_replayed():
    a = np.loadtxt(DATA / "zara1.txt")
    pid = 10
    m = ReplayMotion(None, DATA / "zara1.txt", replace_pedestrian=pid, time_offset_s=4.0)
    t, xy = m.replaced_trajectory()
    rows = a[a[:, 1] == pid]
    np.testing.assert_allclose(xy, rows[np.argsort(rows[:, 0]), 2:4])
    np.testing.assert_allclose(t, (np.sort(rows[:, 0]) - a[:, 0].min()) / 10 * 0.4 - 4.0)
    for tt in np.linspace(t[0], t[-1], 30):
        m.step(_ctx(float(tt)))
        assert pid not in m.ground_truth_ids()
    with pytest.raises(ValueError, match="not in"):
        ReplayMotion(None, DATA / "zara1.txt", replace_pedestrian=99999)


def test_missing_or_malformed_file_is_reported(tmp_path):
    with pytest.raises(FileNotFoundError):
        ReplayMotion(None, tmp_path / "nope.txt")
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3\n4 5 6\n")
    with pytest.raises(ValueError, match="4 columns"):
        ReplayMotion(None, bad)
