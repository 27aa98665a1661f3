"""Pure pipeline algorithms (detection -> DS planner -> MPC); never imports the simulator."""
