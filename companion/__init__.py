"""flowpilot companion: velocity-field guidance and nested-saturation tracking for quadrotors."""

from flowpilot import compiled as _compiled_cache  # noqa: F401  (sets numba's cache directory first)

__version__ = "0.1.0"
