"""A robot whose footprint starts inside an obstacle or a person is refused at load time (exit 2,
one line naming ``robot.start`` and the body), instead of being ejected by a kilonewton contact in
the first physics step; a scenario that starts in contact on purpose declares it."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.config import list_scenarios, load_scenario
from pipeline.types import QOLO_FOOTPRINT
from sim.config import ObstacleSpec
from sim.obstacle_geometry import capsule_overlap
from tests.unit.test_bad_config import GOOD, _run_bad

START = "[robot]\nstart = [0.0, 0.0, 0.0]\n"


def _load(tmp_path, text: str):
    path = tmp_path / "ok.toml"
    path.write_text(text)
    return load_scenario(path)


@pytest.mark.parametrize("body,needles", [
    ("[[obstacles]]\nshape = 'circle'\ncenter = [5.0, 5.0]\n"
     "[[obstacles]]\nshape = 'circle'\ncenter = [6.0, 5.0]\n"
     "[[obstacles]]\nname = 'box_a'\nshape = 'box'\ncenter = [0.3, 0.0]\nhalf_extents = [0.2, 0.2]",
     ('inside obstacles[2] \'box_a\' (box', "robot.start")),
    ("[[obstacles]]\nshape = 'circle'\ncenter = [-0.8, 0.0]\nradius_m = 0.05",  # the rear
     ("inside obstacles[0] (circle",)),
    ("[[obstacles]]\nshape = 'wall'\nstart = [-3.0, 0.35]\nend = [3.0, 0.35]",
     ("inside obstacles[0] (wall",)),
    ("[[obstacles]]\nshape = 'ellipse'\ncenter = [0.0, 1.0]\nsemi_axes = [2.0, 0.7]",
     ("inside obstacles[0] (ellipse",)),
    ("[[obstacles]]\nshape = 'box'\ncenter = [0.0, 0.0]\nhalf_extents = [20.0, 20.0]",  # all of it
     ("inside obstacles[0] (box",)),
    ("[[pedestrians]]\nstart = [3.0, 3.0]\n[[pedestrians]]\nstart = [0.2, 0.1]",
     ("inside pedestrians[1] (a person",)),
    ("[target]\nstart = [0.5, 0.0]", ("inside target (a person",)),
    ("[crowd]\nlayout = 'corridor'\ncenter = [0.0, 2.8]\ncount = 1", ("crowd corridor wall 0",)),
])
def test_a_start_inside_a_body_is_refused_naming_both(tmp_path, capsys, body, needles):
    err = _run_bad(tmp_path, capsys, GOOD + START + body + "\n")
    assert "robot.start" in err and "allow_start_in_contact" in err, err
    for n in needles:
        assert n in err, (n, err)


@pytest.mark.parametrize("body", [
    "[[obstacles]]\nshape = 'circle'\ncenter = [0.6, 0.0]\nradius_m = 0.1",  # 5 cm ahead
    "[[obstacles]]\nshape = 'wall'\nstart = [-3.0, 0.5]\nend = [3.0, 0.5]",  # 5 cm aside
    "[[pedestrians]]\nstart = [0.2, 0.1]\ncollides = false",  # contact-free: overlaps nothing
])
def test_a_start_clear_of_every_body_loads(tmp_path, body):
    assert _load(tmp_path, GOOD + START + body + "\n").robot.start == (0.0, 0.0, 0.0)


def test_a_start_in_contact_on_purpose_loads(tmp_path):
    sc = _load(tmp_path, GOOD + START + "allow_start_in_contact = true\n"
               "[[obstacles]]\nshape = 'box'\ncenter = [0.3, 0.0]\nhalf_extents = [0.2, 0.2]\n")
    assert sc.robot.allow_start_in_contact


@pytest.mark.parametrize("name", ["fault_ped_inside_robot", "fault_pinned_wall"])
def test_the_shipped_fault_scenarios_that_start_in_contact_declare_it(name):
    assert load_scenario(list_scenarios()[name]).robot.allow_start_in_contact


def test_every_shipped_scenario_loads():
    for name, path in list_scenarios().items():
        assert load_scenario(path).name == name


def test_overlap_depth_is_the_footprint_radius_minus_the_surface_distance():
    seg = QOLO_FOOTPRINT.segment((0.0, 0.0, 0.0))
    r = QOLO_FOOTPRINT.radius_m
    disc = ObstacleSpec(shape="circle", center=(1.0, 0.0), radius_m=0.1)
    assert capsule_overlap(seg, r, disc) == pytest.approx(r + 0.1 - 0.95)
    wall = ObstacleSpec(shape="wall", start=(-3.0, 1.0), end=(3.0, 1.0), thickness_m=0.2)
    assert capsule_overlap(seg, r, wall) == pytest.approx(r - 0.9)
    box = ObstacleSpec(shape="box", center=(0.0, 0.0), half_extents=(2.0, 2.0))
    # the whole axis inside: the radius plus the depth of its deepest end (the front, 1.95 m)
    assert capsule_overlap(seg, r, box) == pytest.approx(r + 1.95)
    turned = QOLO_FOOTPRINT.segment((0.0, 0.0, np.pi / 2))  # the rear now points to -y
    assert capsule_overlap(turned, r, ObstacleSpec(shape="circle", center=(0.0, -0.8),
                                                   radius_m=0.05)) > 0
