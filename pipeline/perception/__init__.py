"""Perception (thesis ch. 7): scans to obstacles and the target."""
