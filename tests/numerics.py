"""Numerical helpers shared by the property tests."""

from __future__ import annotations

import math

import numpy as np


def fd_weights(offsets: np.ndarray, order: int) -> np.ndarray:
    """Finite-difference weights of the `order`-th derivative on integer `offsets` (step 1)."""
    offsets = np.asarray(offsets, dtype=float)
    a = np.vander(offsets, len(offsets), increasing=True).T
    b = np.zeros(len(offsets))
    b[order] = math.factorial(order)
    return np.linalg.solve(a, b)
