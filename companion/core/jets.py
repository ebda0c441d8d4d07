"""Truncated Taylor arithmetic ("jets") for exact time derivatives along a trajectory.

A jet of order K is the array ``c`` of the first K+1 normalised Taylor coefficients of a scalar
function of time around the present instant: ``x(t0 + h) = c[0] + c[1] h + ... + c[K] h^K + O(h^(K+1))``,
so the k-th time derivative is ``k! * c[k]``.  Feeding a position jet built from the measured
position, velocity, acceleration and jerk through the velocity-field formulas with these
operations gives the field's value and its first K time derivatives along the vehicle's motion,
exact to rounding, for any composition of formulas (Griewank & Walther, *Evaluating Derivatives*,
2nd ed., SIAM 2008, ch. 13: the recurrences below are theirs).

The order is the length of the arrays, so the same compiled code evaluates plain values
(length 1, for grids) and derivatives (length 4, for the controller).  Vectors in the plane are
arrays of shape (2, K+1).  All functions are compiled with numba and allocate their result.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, fastmath=False)


@_jit
def constant(value: float, n: int) -> np.ndarray:
    """The jet of a constant: value, then zeros (length n)."""
    c = np.zeros(n)
    c[0] = value
    return c


@_jit
def add(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a + b


@_jit
def sub(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a - b


@_jit
def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cauchy product: c_k = sum_j a_j b_(k-j)."""
    n = a.shape[0]
    c = np.zeros(n)
    for k in range(n):
        s = 0.0
        for j in range(k + 1):
            s += a[j] * b[k - j]
        c[k] = s
    return c


@_jit
def div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a / b; b[0] must be non-zero (callers guarantee it)."""
    n = a.shape[0]
    c = np.zeros(n)
    for k in range(n):
        s = a[k]
        for j in range(1, k + 1):
            s -= b[j] * c[k - j]
        c[k] = s / b[0]
    return c


@_jit
def recip(b: np.ndarray) -> np.ndarray:
    """1 / b; b[0] must be non-zero."""
    return div(constant(1.0, b.shape[0]), b)


@_jit
def sqrt(a: np.ndarray) -> np.ndarray:
    """Square root; a[0] must be positive."""
    n = a.shape[0]
    c = np.zeros(n)
    c[0] = math.sqrt(a[0])
    for k in range(1, n):
        s = a[k]
        for j in range(1, k):
            s -= c[j] * c[k - j]
        c[k] = s / (2.0 * c[0])
    return c


@_jit
def tanh(a: np.ndarray) -> np.ndarray:
    """Hyperbolic tangent, from c' = (1 - c^2) a'."""
    n = a.shape[0]
    c = np.zeros(n)
    d = np.zeros(n)  # d = 1 - c^2
    c[0] = math.tanh(a[0])
    d[0] = 1.0 - c[0] * c[0]
    for k in range(1, n):
        s = 0.0
        for j in range(1, k + 1):
            s += j * a[j] * d[k - j]
        c[k] = s / k
        s = 0.0
        for i in range(k + 1):
            s += c[i] * c[k - i]
        d[k] = -s
    return c


@_jit
def sincos(a: np.ndarray):
    """(sin a, cos a), from s' = c a' and c' = -s a'."""
    n = a.shape[0]
    s = np.zeros(n)
    c = np.zeros(n)
    s[0] = math.sin(a[0])
    c[0] = math.cos(a[0])
    for k in range(1, n):
        ss = 0.0
        cc = 0.0
        for j in range(1, k + 1):
            ss += j * a[j] * c[k - j]
            cc += j * a[j] * s[k - j]
        s[k] = ss / k
        c[k] = -cc / k
    return s, c


@_jit
def sign(a: np.ndarray) -> float:
    """Sign of the function just after the present instant: that of its first non-zero
    coefficient (0.0 only for the zero jet)."""
    for k in range(a.shape[0]):
        if a[k] > 0.0:
            return 1.0
        if a[k] < 0.0:
            return -1.0
    return 0.0


@_jit
def absolute(a: np.ndarray) -> np.ndarray:
    """|a| as the one-sided jet just after the present instant (|x| is not differentiable where
    x crosses zero; the side the motion is heading to is taken)."""
    return a * sign(a)


# --- vectors in the plane, shape (2, n) ---------------------------------------------------------


@_jit
def dot2(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return mul(u[0], v[0]) + mul(u[1], v[1])


@_jit
def scale2(s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Scalar jet times vector jet."""
    out = np.empty_like(u)
    out[0] = mul(s, u[0])
    out[1] = mul(s, u[1])
    return out


@_jit
def perp2(u: np.ndarray) -> np.ndarray:
    """Rotation by +90 degrees (counter-clockwise, z up): (x, y) -> (-y, x)."""
    out = np.empty_like(u)
    out[0] = -u[1]
    out[1] = u[0]
    return out


@_jit
def norm2(u: np.ndarray) -> np.ndarray:
    """Euclidean length; u[:, 0] must be non-zero."""
    return sqrt(dot2(u, u))


@_jit
def normalize2(u: np.ndarray) -> np.ndarray:
    """u / |u|; u[:, 0] must be non-zero."""
    return scale2(recip(norm2(u)), u)


def derivatives(c: np.ndarray) -> np.ndarray:
    """Time derivatives (value, first, second, ...) from Taylor coefficients along the last axis."""
    c = np.asarray(c, dtype=float)
    factorials = np.array([math.factorial(k) for k in range(c.shape[-1])], dtype=float)
    return c * factorials


def from_derivatives(d: np.ndarray) -> np.ndarray:
    """Taylor coefficients from time derivatives (value, first, second, ...) along the last axis."""
    d = np.asarray(d, dtype=float)
    factorials = np.array([math.factorial(k) for k in range(d.shape[-1])], dtype=float)
    return d / factorials
