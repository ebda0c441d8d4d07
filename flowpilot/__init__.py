"""What the companion and the simulator both use: transition tables (:mod:`flowpilot.statemachine`),
the MAVLink connection-URL grammar (:mod:`flowpilot.endpoints`) and numba's compile cache
(:mod:`flowpilot.compiled`).  Imports neither of them."""
