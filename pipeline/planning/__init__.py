"""High-level DS planner (thesis ch. 5): modulated dynamical systems."""
