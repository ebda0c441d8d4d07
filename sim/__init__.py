"""flowpilot simulator: a quadrotor plant and an emulated autopilot."""
