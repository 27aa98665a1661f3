"""The Qolo MJCF: compiles without warnings, every element named, public parameters."""

import mujoco
import numpy as np
import pytest

from sim import constants as C
from sim.config import LidarConfig, ObstacleSpec, WorldSpec
from sim.pedestrians import PedestrianSpec
from sim.world import World


@pytest.mark.parametrize("path", [C.ROBOT_XML, C.SCENE_XML])
def test_model_compiles_without_warnings(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=50)
    assert not np.any(data.warning.number), data.warning.number


def _names(model, objtype, count):
    return [mujoco.mj_id2name(model, objtype, i) for i in range(count)]


def test_every_element_of_the_robot_and_scene_is_named():
    world = World(
        WorldSpec(
            pedestrians=(PedestrianSpec(start=(2, 0)),),
            obstacles=(ObstacleSpec(shape="ellipse", center=(3, 1)), ObstacleSpec(shape="wall")),
            lidar=LidarConfig(backend="rangefinder", beams=16),
        ),
        np.random.default_rng(0),
    )
    m = world.model
    ot = mujoco.mjtObj
    for objtype, n in [
        (ot.mjOBJ_BODY, m.nbody), (ot.mjOBJ_GEOM, m.ngeom), (ot.mjOBJ_JOINT, m.njnt),
        (ot.mjOBJ_SITE, m.nsite), (ot.mjOBJ_ACTUATOR, m.nu), (ot.mjOBJ_SENSOR, m.nsensor),
    ]:
        names = _names(m, objtype, n)
        start = 1 if objtype == ot.mjOBJ_BODY else 0  # body 0 is the world
        assert all(names[start:]), (objtype, names)
    assert not np.any(world.data.warning.number)


def test_public_parameters_of_qolo():
    m = mujoco.MjModel.from_xml_path(str(C.SCENE_XML))
    base = m.body(C.BASE_BODY).id
    total = m.body_subtreemass[base]
    assert total == pytest.approx(53.0, abs=1.0)
    lw = m.body("left_wheel").pos
    rw = m.body("right_wheel").pos
    assert lw[1] - rw[1] == pytest.approx(C.TRACK_M)
    assert m.geom("left_wheel").size[0] == pytest.approx(C.WHEEL_RADIUS_M)
    fp = m.geom(C.FOOTPRINT_GEOM)
    assert fp.size[0] == pytest.approx(0.40)
    assert m.site(C.FRONT_LIDAR_SITE).pos[2] == pytest.approx(0.465)
    assert m.site(C.REAR_LIDAR_SITE).pos[2] == pytest.approx(0.363)
    # Castors are frictionless: condim 1 with priority over the floor.
    for name in ("left_castor", "right_castor"):
        g = m.geom(name)
        assert g.condim[0] == 1 and g.priority[0] == 1
    assert "left" in m.actuator(0).name and "right" in m.actuator(1).name
