"""Qolo testbed simulator: MuJoCo world building, robot, LIDAR, pedestrians, contacts, rendering."""
