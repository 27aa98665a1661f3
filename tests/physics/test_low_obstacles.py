"""No ghost obstacles: a low box across Qolo's path stops it and is a collision; a box too low to be
an obstacle for Qolo (it rolls over it) is refused at load time; the low body that makes low boxes
solid touches nothing else (floor, pedestrians, the LIDAR rays), so tall obstacles and people are
met by the footprint capsule exactly as before."""

import mujoco
import numpy as np
import pytest

from experiments.cli import main
from experiments.config import parse_scenario
from experiments.episode import Episode
from pipeline.types import QOLO_FOOTPRINT
from sim import constants as C
from sim.config import LidarConfig, ObstacleSpec, WorldSpec
from sim.pedestrians import PedestrianSpec
from sim.world import World

BOX_FACE_X = 1.1  # the near face of the box across the path


def _go_to_goal_through_a_box(height_m: float) -> dict:
    """Qolo drives go_to_goal on the LIDAR (which does not see a box this low) towards a goal
    behind a 3 m wide box."""
    return {
        "name": "low_box",
        "duration_s": 4.0,
        "robot": {"start": [0.0, 0.0, 0.0]},
        "goal": {"position": [2.5, 0.0]},
        "obstacles": [
            {"shape": "box", "center": [BOX_FACE_X + 0.1, 0.0], "half_extents": [0.1, 1.5],
             "height_m": height_m}
        ],
        "pipeline": {"control": {"controller": "go_to_goal"}, "planning": {"attractor": "goal"}},
    }


@pytest.mark.parametrize("height_m", [C.MIN_OBSTACLE_HEIGHT_M, 0.12])
def test_a_low_box_across_the_path_stops_the_robot_and_is_a_collision(height_m):
    ep = Episode(parse_scenario(_go_to_goal_through_a_box(height_m), "<test>"), 0)
    ep.reset()
    ep.run()
    s = ep.summary()
    front_x = ep.world.robot_truth().pose[0] + QOLO_FOOTPRINT.front_x_m + QOLO_FOOTPRINT.radius_m
    assert front_x < BOX_FACE_X + 0.02  # pressed against the box, not through it
    assert s["collisions_obstacles"] >= 1 and s["collisions"] >= 1
    assert s["max_contact_force_n"] > 0.0
    assert s["min_clearance_m"] < 0.0
    assert s["success"] is False


def test_a_box_lower_than_qolo_rolls_over_is_refused_naming_the_key(tmp_path, capsys):
    scenario = tmp_path / "one_cm_box.toml"
    scenario.write_text(
        'name = "one_cm_box"\nduration_s = 1.0\n[goal]\nposition = [2.5, 0.0]\n'
        "[[obstacles]]\nshape = 'box'\ncenter = [1.2, 0.0]\nhalf_extents = [0.1, 1.5]\n"
        "height_m = 0.01\n",
        encoding="utf-8",
    )
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "one_cm_box.toml" in err and "obstacles[0].height_m" in err and "roll over" in err
    assert not out.exists()
    with pytest.raises(ValueError, match=r"obstacles\.height_m.*roll over"):
        ObstacleSpec(shape="box", height_m=0.01)


def _collides(m: mujoco.MjModel, a: int, b: int) -> bool:
    """MuJoCo's contype/conaffinity filter for a pair of geoms."""
    return bool(
        (m.geom_contype[a] & m.geom_conaffinity[b]) or (m.geom_contype[b] & m.geom_conaffinity[a])
    )


def _world(**kwargs) -> World:
    return World(WorldSpec(**kwargs), np.random.default_rng(0))


def test_the_low_body_touches_low_static_obstacles_only_and_encloses_the_low_parts():
    w = _world(
        pedestrians=(PedestrianSpec(start=(2.0, 2.0)),),
        obstacles=(
            ObstacleSpec(shape="box", center=(3.0, 0.0), height_m=0.05),
            ObstacleSpec(shape="box", center=(-3.0, 0.0), height_m=C.FOOTPRINT_Z_M),
        ),
    )
    m = w.model
    low = [m.geom(g).id for g in C.LOW_BODY_GEOMS]
    low_box, tall_box = m.geom("obstacle_000").id, m.geom("obstacle_001").id
    others = [m.geom(g).id for g in (C.FLOOR_GEOM, "pedestrian_000", "left_wheel", "left_castor")]
    for g in low:
        assert _collides(m, g, low_box)
        assert not any(_collides(m, g, o) for o in [tall_box, *others])
        assert m.geom_group[g] == 3  # collision group: not drawn, not seen by the LIDAR
    fp = m.geom(C.FOOTPRINT_GEOM).id
    assert _collides(m, fp, low_box) and _collides(m, fp, tall_box)
    # The footprint's outline from 1 cm above the floor to the capsule axis: every part lower
    # than the capsule (wheels, castors, base) is inside it.
    front, middle, rear = (m.geom(g) for g in C.LOW_BODY_GEOMS)
    r = QOLO_FOOTPRINT.radius_m
    assert front.size[0] == pytest.approx(r) and rear.size[0] == pytest.approx(r)
    assert front.pos[0] == pytest.approx(QOLO_FOOTPRINT.front_x_m)
    assert rear.pos[0] == pytest.approx(QOLO_FOOTPRINT.rear_x_m)
    assert middle.size[1] == pytest.approx(r)
    assert middle.size[0] * 2 == pytest.approx(QOLO_FOOTPRINT.front_x_m - QOLO_FOOTPRINT.rear_x_m)
    for g, half_z in ((front, front.size[1]), (middle, middle.size[2]), (rear, rear.size[1])):
        assert g.pos[2] - half_z == pytest.approx(C.LOW_BODY_BOTTOM_Z_M)
        assert g.pos[2] + half_z == pytest.approx(C.FOOTPRINT_Z_M)
    assert C.LOW_BODY_BOTTOM_Z_M < C.MIN_OBSTACLE_HEIGHT_M
    # Adding it leaves Qolo's mass where it was.
    assert m.body_subtreemass[m.body(C.BASE_BODY).id] == pytest.approx(53.0, abs=1.0)


def test_driving_on_the_floor_and_into_a_pedestrian_never_uses_the_low_body():
    w = _world(pedestrians=(PedestrianSpec(start=(1.5, 0.0), radius_m=0.25),))
    low = {w.model.geom(g).id for g in C.LOW_BODY_GEOMS}
    w.set_command(0.8, 0.0)
    met = False
    for _ in range(60):
        w.advance()
        pairs = {(int(c.geom1), int(c.geom2)) for c in w.data.contact[: w.data.ncon]}
        assert not any(a in low or b in low for a, b in pairs)
        met = met or len(w.contacts().pedestrians) > 0
    assert met


def test_a_tall_obstacle_is_met_by_the_footprint_capsule_alone():
    w = _world(obstacles=(ObstacleSpec(shape="box", center=(1.5, 0.0), half_extents=(0.1, 1.0)),))
    fp = w.model.geom(C.FOOTPRINT_GEOM).id
    box = w.model.geom("obstacle_000").id
    w.set_command(0.5, 0.0)
    for _ in range(100):
        w.advance()
        robot = {
            int(c.geom1) + int(c.geom2) - box
            for c in w.data.contact[: w.data.ncon]
            if box in (int(c.geom1), int(c.geom2))
        }
        if robot:
            assert robot == {fp}
            assert list(w.contacts().obstacles) == [0]
            return
    pytest.fail("the robot never reached the box")


@pytest.mark.parametrize("backend", ["multiray", "rangefinder"])
def test_the_lidar_rays_do_not_hit_the_low_body(backend):
    w = _world(lidar=LidarConfig(backend=backend, beams=90))
    mujoco.mj_forward(w.model, w.data)
    for sensor in w.lidar.config.enabled:
        assert np.isinf(w.lidar.raw_ranges(w.data, sensor)).all()
