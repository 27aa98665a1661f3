"""Driving into a pedestrian is a recorded collision with a positive contact force."""

import numpy as np

from sim.config import WorldSpec
from sim.pedestrians import PedestrianSpec
from sim.world import World


def test_drive_into_pedestrian_records_contact_with_positive_force():
    world = World(WorldSpec(pedestrians=(PedestrianSpec(start=(1.5, 0.0), radius_m=0.25),)),
                  np.random.default_rng(0))
    world.set_command(0.8, 0.0)
    hit_force = 0.0
    hit = False
    for _ in range(60):
        world.advance()
        c = world.contacts()
        if len(c.pedestrians):
            hit = True
            hit_force = max(hit_force, c.max_force_n)
    assert hit and hit_force > 0.0


def test_no_contact_when_the_robot_stays_away():
    world = World(WorldSpec(pedestrians=(PedestrianSpec(start=(3.0, 3.0)),)), np.random.default_rng(0))
    world.set_command(0.5, 0.0)
    for _ in range(20):
        world.advance()
        assert len(world.contacts().pedestrians) == 0
