"""flowpilot simulator: a quadrotor plant and an emulated autopilot."""

from flowpilot import compiled as _compiled_cache  # noqa: F401  (sets numba's cache directory first)
