"""Truncated Taylor arithmetic ("jets") for exact time derivatives along a trajectory.

A jet of order K holds the first K+1 normalised Taylor coefficients ``c`` of a scalar function of
time around the present instant: ``x(t0 + h) = c[0] + c[1] h + ... + c[K] h^K + O(h^(K+1))``,
so the k-th time derivative is ``k! * c[k]``.  Feeding a position jet built from the measured
position, velocity, acceleration and jerk through the velocity-field formulas with these
operations gives the field's value and its first K time derivatives along the vehicle's motion,
exact to rounding, for any composition of formulas (Griewank & Walther, *Evaluating Derivatives*,
2nd ed., SIAM 2008, ch. 13: the recurrences below are theirs).

Representation
--------------
In compiled code a jet is a tuple of K+1 floats and a vector in the plane a pair of jets ``(x,
y)``: the operations build their results in registers and allocate nothing.  The order is the
tuple's length, fixed when a caller is compiled (one compiled version for each length); the field
uses ``ORDER`` = 3, for plain values too (grids, ``unit_at``: the higher coefficients zero, see
``ZERO``), so one compiled field serves the controller and the plots.  The same functions also take
1-D numpy arrays (any length; vectors as arrays of shape (2, K+1)) and then return arrays, which
they allocate: the form for Python callers and tests.  Both forms run the same code (the same
recurrences in the same order, so the same results); only building a result differs, in three
helpers resolved by type when a caller is compiled (``_zeros``, ``_set``, ``vector``).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.core import types
from numba.cpython.unsafe.tuple import tuple_setitem
from numba.extending import overload

_jit = numba.njit(cache=True, fastmath=False)

ORDER = 3  # of the field's jets: the value and three time derivatives
ZERO = (0.0,) * (ORDER + 1)  # the zero jet of that order, for building others as long (``constant``)


# --- the two forms: what differs between a tuple and an array (numba overloads, by type) ----------


def _zeros(like):
    """A zero jet as long as ``like`` (a jet, or a length for an array)."""


def _set(c, k: int, value: float):
    """``c`` with coefficient k set to ``value``: a new tuple, or the array itself, written (only
    ever applied to a result being built)."""


def vector(x, y):
    """The vector of two jets: the pair, or an array (2, K+1)."""
    return (x, y) if isinstance(x, tuple) else np.array((x, y), dtype=float)


@overload(_zeros)
def _zeros_typed(like):
    if isinstance(like, types.Integer):
        return lambda like: np.zeros(like)
    if isinstance(like, types.Array):
        return lambda like: np.zeros(like.shape[0])
    zero = (0.0,) * like.count
    return lambda like: zero


@overload(_set)
def _set_typed(c, k, value):
    if isinstance(c, types.Array):
        def write(c, k, value):
            c[k] = value
            return c
        return write
    return lambda c, k, value: tuple_setitem(c, k, value)


@overload(vector)
def _vector_typed(x, y):
    if isinstance(x, types.Array):
        def stack(x, y):
            out = np.empty((2, x.shape[0]))
            out[0] = x
            out[1] = y
            return out
        return stack
    return lambda x, y: (x, y)


# --- scalar jets ----------------------------------------------------------------------------------


@_jit
def constant(value: float, like):
    """The jet of a constant: value, then zeros; as long as ``like`` (a jet, e.g. ``ZERO``, or for an
    array a length)."""
    return _set(_zeros(like), 0, value)


@_jit
def line(value: float, rate: float, like):
    """The jet of ``value + rate h`` (rate per second), as long as ``like``."""
    c = constant(value, like)
    if len(c) > 1:
        c = _set(c, 1, rate)
    return c


@_jit
def add(a, b):
    c = _zeros(a)
    for k in range(len(a)):
        c = _set(c, k, a[k] + b[k])
    return c


@_jit
def sub(a, b):
    c = _zeros(a)
    for k in range(len(a)):
        c = _set(c, k, a[k] - b[k])
    return c


@_jit
def neg(a):
    c = _zeros(a)
    for k in range(len(a)):
        c = _set(c, k, -a[k])
    return c


@_jit
def scale(a, factor: float):
    """The jet times a plain number."""
    c = _zeros(a)
    for k in range(len(a)):
        c = _set(c, k, a[k] * factor)
    return c


@_jit
def shift(a, value: float):
    """The jet plus a plain number: only its value changes."""
    c = _set(_zeros(a), 0, a[0] + value)
    for k in range(1, len(a)):
        c = _set(c, k, a[k])
    return c


@_jit
def mul(a, b):
    """Cauchy product: c_k = sum_j a_j b_(k-j)."""
    c = _zeros(a)
    for k in range(len(a)):
        s = 0.0
        for j in range(k + 1):
            s += a[j] * b[k - j]
        c = _set(c, k, s)
    return c


@_jit
def div(a, b):
    """a / b; b[0] must be non-zero (callers guarantee it)."""
    c = _zeros(a)
    for k in range(len(a)):
        s = a[k]
        for j in range(1, k + 1):
            s -= b[j] * c[k - j]
        c = _set(c, k, s / b[0])
    return c


@_jit
def recip(b):
    """1 / b; b[0] must be non-zero."""
    return div(constant(1.0, b), b)


@_jit
def sqrt(a):
    """Square root; a[0] must be positive."""
    c = _set(_zeros(a), 0, math.sqrt(a[0]))
    for k in range(1, len(a)):
        s = a[k]
        for j in range(1, k):
            s -= c[j] * c[k - j]
        c = _set(c, k, s / (2.0 * c[0]))
    return c


@_jit
def tanh(a):
    """Hyperbolic tangent, from c' = (1 - c^2) a'."""
    c = _set(_zeros(a), 0, math.tanh(a[0]))
    d = _set(_zeros(a), 0, 1.0 - c[0] * c[0])  # d = 1 - c^2
    for k in range(1, len(a)):
        s = 0.0
        for j in range(1, k + 1):
            s += j * a[j] * d[k - j]
        c = _set(c, k, s / k)
        s = 0.0
        for i in range(k + 1):
            s += c[i] * c[k - i]
        d = _set(d, k, -s)
    return c


@_jit
def sincos(a):
    """(sin a, cos a), from s' = c a' and c' = -s a'."""
    s = _set(_zeros(a), 0, math.sin(a[0]))
    c = _set(_zeros(a), 0, math.cos(a[0]))
    for k in range(1, len(a)):
        ss = 0.0
        cc = 0.0
        for j in range(1, k + 1):
            ss += j * a[j] * c[k - j]
            cc += j * a[j] * s[k - j]
        s = _set(s, k, ss / k)
        c = _set(c, k, -cc / k)
    return s, c


@_jit
def sign(a) -> float:
    """Sign of the function just after the present instant: that of its first non-zero
    coefficient (0.0 only for the zero jet)."""
    for k in range(len(a)):
        if a[k] > 0.0:
            return 1.0
        if a[k] < 0.0:
            return -1.0
    return 0.0


@_jit
def absolute(a):
    """|a| as the one-sided jet just after the present instant (|x| is not differentiable where
    x crosses zero; the side the motion is heading to is taken)."""
    return scale(a, sign(a))


# --- vectors in the plane: (x, y) -----------------------------------------------------------------


@_jit
def add2(u, v):
    return vector(add(u[0], v[0]), add(u[1], v[1]))


@_jit
def sub2(u, v):
    return vector(sub(u[0], v[0]), sub(u[1], v[1]))


@_jit
def times2(u, factor: float):
    """Vector jet times a plain number."""
    return vector(scale(u[0], factor), scale(u[1], factor))


@_jit
def constant2(x: float, y: float, like):
    """The jet of a constant vector, as long as ``like``."""
    return vector(constant(x, like), constant(y, like))


@_jit
def dot2(u, v):
    return add(mul(u[0], v[0]), mul(u[1], v[1]))


@_jit
def scale2(s, u):
    """Scalar jet times vector jet."""
    return vector(mul(s, u[0]), mul(s, u[1]))


@_jit
def perp2(u):
    """Rotation by +90 degrees (counter-clockwise, z up): (x, y) -> (-y, x)."""
    return vector(neg(u[1]), u[0])


@_jit
def norm2(u):
    """Euclidean length; u's value (u[0][0], u[1][0]) must be non-zero."""
    return sqrt(dot2(u, u))


@_jit
def normalize2(u):
    """u / |u|; u's value must be non-zero."""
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
