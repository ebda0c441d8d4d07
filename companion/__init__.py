"""flowpilot companion: velocity-field guidance and nested-saturation tracking for quadrotors."""

__version__ = "0.1.0"
