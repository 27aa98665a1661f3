"""Low-level control (thesis ch. 6): from desired velocity to unicycle commands."""
