"""flowpilot simulator: a quadrotor plant and an emulated autopilot."""

from companion import _compiled_cache  # noqa: F401  (sets numba's cache directory first)
