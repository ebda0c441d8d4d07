"""The guidance velocity field: attraction to a path (Sec. 4) and hydrodynamic evasion (Sec. 5).

All positions are in the local ENU frame (x east, y north, metres), the paper's x-y plane.  The
field is a unit vector ``V(p)``; the desired horizontal velocity is ``Kv V`` (eq. 37).

Time derivatives
----------------
:meth:`VelocityField.evaluate` returns V and its first three time derivatives *along the
vehicle's motion*: it builds the Taylor jet of the position from the measured horizontal position,
velocity, acceleration and jerk, and pushes it through the same formulas with jet arithmetic
(:mod:`companion.core.jets`).  The controller feeds it the measured position and velocity and, for the
acceleration and jerk, ``g`` times the tilt and tilt rate its attitude state holds (PAPER.md,
eqs. 38-39: p'' = (g theta, -g phi), p''' = (g theta', -g phi') at zero yaw).  One mechanism serves
any number of obstacles; nothing is expanded by hand.

Paths
-----
A path is a compiled kernel ``(params, p_jet) -> (s_jet, n_jet)`` giving the signed distance ``s``
(positive on the side the unit normal ``n`` points to) and ``n`` itself, as jets, selected by the
path's ``kind`` in :func:`_path_kernel`, and a ``direction`` (+1 or -1): the tangential field is
``direction * perp(n)``, ``perp`` being the counter-clockwise quarter turn.  :class:`CirclePath` and
:class:`LinePath` are the shapes provided; a new shape is a kernel, a line in :func:`_path_kernel`
and a small class, and nothing else changes.

The attractive field (35) is written without trigonometry (PAPER.md): with F1 = tanh(gamma s / 2),
``F1 V_ac = -tanh(gamma s / 2) n`` and ``V_tg = direction * perp(n)``.

Obstacles and the options
-------------------------
Each obstacle bends the field left by the previous ones (eqs. 40-45), furthest first (Remark 1);
"furthest" is by clearance to the obstacle's (field) wall at the present position, ties kept in
the order the obstacles were given.  :class:`FieldOptions` holds the improvements on the published
field, each a named option; ``FieldOptions.published()`` is the field exactly as published.

``vortex``     a tangential term ``vortex * sense * (r/rho)^4 * perp(xi)/|xi|`` added to each
               obstacle's evasive field: a circulation equal to ``vortex`` at the wall that fades
               within a few radii.  It has no normal component, so the wall condition holds; for
               0 < vortex < 2 it moves both stagnation points of each cylinder off the axis of the
               incoming flow (to sin(theta) = -vortex/2 on the wall), so an exactly head-on
               approach is turned to one side instead of being led into the upstream stagnation
               point, and no closed streamline appears (at 2 and above one would: the vehicle could
               circle the obstacle for ever).  ``sense`` is the obstacle's (default: the path's
               direction of travel).
``margin_m``   the field treats each obstacle as larger by this much (clearance for tracking error).
``smooth_blend`` replaces F2 = 1 - tanh(gamma |s| / 2), whose kink at s = 0 makes the second
               derivative of V jump as the vehicle crosses the path, with F2 = 1 - tanh^2(gamma s/2),
               smooth and equal to 1 on the path.

Singular places (each has a defined value; none raises, none returns NaN)
-----------------------------------------------------------------------
* Circle centre: the normal is undefined; within 1e-9 m of the centre ``n = (1, 0)`` (east) with
  zero derivatives, so the field there points east-ward off the centre (any direction is as good).
* Obstacle centre (within 1e-9 m): that obstacle leaves the field unchanged.
* Inside an obstacle's (field) radius: the wall's tangential field plus an outward push growing
  from zero at the wall, ``2 (V - (n.V) n) + vortex*sense*perp(n) + 4 (1 - rho/r) n``; continuous
  with the outside field at the wall.
* Stagnation points (the evasive vector of one obstacle shorter than 1e-9): the field takes the
  wall tangent ``sense * perp(n)`` with zero derivatives there.  Near a stagnation point the
  derivatives are large; the controller's saturations and the lean limit bound the response.
* Two obstacles swapping places in the furthest-to-closest order: the composed field jumps (the
  composition does not commute); the order is re-evaluated at every call, ties broken by index.
* Overlapping obstacles are refused when a mission is loaded (:mod:`companion.mission`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numba
import numpy as np

from companion.core import jets

_EPS_M = 1e-9
_jit = numba.njit(cache=True)


# --- paths ----------------------------------------------------------------------------------------


@_jit
def _circle_kernel(params: np.ndarray, p: np.ndarray):
    """Circle with params (cx, cy, r): s = |p - c| - r, n = (p - c)/|p - c| (outward)."""
    n = p.shape[1]
    xi = np.empty_like(p)
    xi[0] = p[0] - jets.constant(params[0], n)
    xi[1] = p[1] - jets.constant(params[1], n)
    dist0 = np.sqrt(xi[0, 0] ** 2 + xi[1, 0] ** 2)
    if dist0 < _EPS_M:
        normal = np.zeros_like(p)
        normal[0, 0] = 1.0
        return jets.constant(-params[2], n), normal
    dist = jets.norm2(xi)
    return dist - jets.constant(params[2], n), jets.scale2(jets.recip(dist), xi)


@_jit
def _line_kernel(params: np.ndarray, p: np.ndarray):
    """Line through (ax, ay) with unit direction (dx, dy): n = (dy, -dx) is the right-hand normal,
    s = (p - a).n; travel is along +d (direction +1)."""
    n = p.shape[1]
    normal = np.zeros_like(p)
    normal[0, 0] = params[3]
    normal[1, 0] = -params[2]
    s = (p[0] - jets.constant(params[0], n)) * params[3] - (p[1] - jets.constant(params[1], n)) * params[2]
    return s, normal


_CIRCLE, _LINE = 0, 1


@_jit
def _path_kernel(kind: int, params: np.ndarray, p: np.ndarray):
    """The path kernels by kind; a new shape adds its kernel here and a class below."""
    if kind == _CIRCLE:
        return _circle_kernel(params, p)
    return _line_kernel(params, p)


class Path(Protocol):
    """What the field needs of a path (see the module docstring)."""

    kind: int
    direction: float

    def kernel_params(self) -> np.ndarray: ...


class _PathQueries:
    """Closest point, tangent and signed distance, derived once from a path's kernel."""

    def signed_distance_m(self, pos_enu_m) -> float:
        s, _ = _path_kernel(self.kind, self.kernel_params(), np.asarray(pos_enu_m, dtype=float)[:2].reshape(2, 1).copy())
        return float(s[0])

    def normal(self, pos_enu_m) -> np.ndarray:
        _, n = _path_kernel(self.kind, self.kernel_params(), np.asarray(pos_enu_m, dtype=float)[:2].reshape(2, 1).copy())
        return n[:, 0].copy()

    def closest_point_enu_m(self, pos_enu_m) -> np.ndarray:
        p = np.asarray(pos_enu_m, dtype=float)[:2]
        return p - self.signed_distance_m(p) * self.normal(p)

    def tangent(self, pos_enu_m) -> np.ndarray:
        n = self.normal(pos_enu_m)
        return self.direction * np.array([-n[1], n[0]])


@dataclass(frozen=True)
class CirclePath(_PathQueries):
    """Circle of eqs. (25)-(31): centre (east, north) in metres, radius, sense of travel seen from
    above (counter-clockwise in the paper)."""

    centre_enu_m: tuple[float, float]
    radius_m: float
    clockwise: bool = False
    kind = _CIRCLE

    @property
    def direction(self) -> float:
        return -1.0 if self.clockwise else 1.0

    def kernel_params(self) -> np.ndarray:
        return np.array([self.centre_enu_m[0], self.centre_enu_m[1], self.radius_m], dtype=float)


@dataclass(frozen=True)
class LinePath(_PathQueries):
    """Straight line through a point, travelled along a heading (ENU, counter-clockwise from east)."""

    point_enu_m: tuple[float, float]
    heading_enu_rad: float
    kind = _LINE
    direction = 1.0

    def kernel_params(self) -> np.ndarray:
        return np.array(
            [self.point_enu_m[0], self.point_enu_m[1], np.cos(self.heading_enu_rad), np.sin(self.heading_enu_rad)]
        )


# --- obstacles and options ------------------------------------------------------------------------


@dataclass(frozen=True)
class Obstacle:
    """Virtual cylindrical obstacle: centre (east, north) metres, radius metres.  ``sense`` of the
    vortex option: +1 counter-clockwise, -1 clockwise, 0 = follow the path's direction."""

    centre_enu_m: tuple[float, float]
    radius_m: float
    name: str = ""
    sense: int = 0

    def clearance_m(self, pos_enu_m) -> float:
        """Distance from a point to the obstacle's wall (negative inside)."""
        p = np.asarray(pos_enu_m, dtype=float)[:2]
        return float(np.hypot(p[0] - self.centre_enu_m[0], p[1] - self.centre_enu_m[1]) - self.radius_m)


@dataclass(frozen=True)
class FieldOptions:
    """Named improvements on the published field (see the module docstring)."""

    vortex: float = 0.0
    margin_m: float = 0.0
    smooth_blend: bool = False

    @classmethod
    def published(cls) -> "FieldOptions":
        """The field exactly as published: eqs. (35) and (42)-(45), nothing added."""
        return cls(vortex=0.0, margin_m=0.0, smooth_blend=False)

    @classmethod
    def default(cls) -> "FieldOptions":
        """flowpilot's default; the README compares it with the published field."""
        return cls(vortex=1.5, margin_m=0.5, smooth_blend=False)


@dataclass(frozen=True)
class FieldSample:
    """V and its first three time derivatives along the motion, ENU, shape (4, 2): row k is the
    k-th derivative (unit vector, 1/s, 1/s^2, 1/s^3)."""

    unit_derivs: np.ndarray

    @property
    def unit(self) -> np.ndarray:
        return self.unit_derivs[0]


# --- the composed field ---------------------------------------------------------------------------


@_jit
def _attractive(path_kind, path_params, direction, gamma, smooth, p):
    s, nrm = _path_kernel(path_kind, path_params, p)
    half = 0.5 * gamma
    f1 = jets.tanh(s * half)
    if smooth:
        f2 = jets.constant(1.0, s.shape[0]) - jets.mul(f1, f1)
    else:
        f2 = jets.constant(1.0, s.shape[0]) - jets.tanh(jets.absolute(s) * half)
    w = jets.scale2(-f1, nrm) + jets.scale2(f2 * direction, jets.perp2(nrm))
    return jets.normalize2(w)


@_jit
def _evade(v, cx, cy, radius, sense, vortex, p):
    n = p.shape[1]
    xi = np.empty_like(p)
    xi[0] = p[0] - jets.constant(cx, n)
    xi[1] = p[1] - jets.constant(cy, n)
    rho0 = np.sqrt(xi[0, 0] ** 2 + xi[1, 0] ** 2)
    if rho0 < _EPS_M:
        return v
    rho2 = jets.dot2(xi, xi)
    rho = jets.sqrt(rho2)
    xi_hat = jets.scale2(jets.recip(rho), xi)
    if rho0 >= radius:
        a = jets.recip(rho2) * (radius * radius)  # (r/rho)^2
        xv = jets.dot2(xi, v)
        vev = jets.scale2(a + jets.constant(1.0, n), v) - jets.scale2(jets.div(jets.mul(a, xv), rho2) * 2.0, xi)
        if vortex != 0.0:
            # (r/rho)^4: as strong as the doublet at the wall, gone within a few radii (a slower
            # (r/rho)^2 decay bent the field near obstacles beside the path twice as much)
            vev = vev + jets.scale2(jets.mul(a, a) * (vortex * sense), jets.perp2(xi_hat))
    else:
        nv = jets.dot2(xi_hat, v)
        vev = (v - jets.scale2(nv, xi_hat)) * 2.0 + jets.scale2(
            jets.constant(1.0, n) * 4.0 - rho * (4.0 / radius), xi_hat
        )
        if vortex != 0.0:
            vev = vev + jets.perp2(xi_hat) * (vortex * sense)
    if np.sqrt(vev[0, 0] ** 2 + vev[1, 0] ** 2) < _EPS_M:
        out = np.zeros_like(v)
        out[0, 0] = -sense * xi_hat[1, 0]
        out[1, 0] = sense * xi_hat[0, 0]
        return out
    return jets.normalize2(vev)


@_jit
def _field_unit(path_kind, path_params, direction, gamma, smooth, obstacles, vortex, p):
    """Unit field jet (2, n) at position jet p (2, n).  obstacles: (N, 4) rows cx, cy, radius, sense."""
    v = _attractive(path_kind, path_params, direction, gamma, smooth, p)
    count = obstacles.shape[0]
    if count == 0:
        return v
    clearance = np.empty(count)
    for i in range(count):
        clearance[i] = np.hypot(p[0, 0] - obstacles[i, 0], p[1, 0] - obstacles[i, 1]) - obstacles[i, 2]
    order = np.argsort(-clearance, kind="mergesort")
    for i in order:
        v = _evade(v, obstacles[i, 0], obstacles[i, 1], obstacles[i, 2], obstacles[i, 3], vortex, p)
    return v


@_jit
def _field_grid(path_kind, path_params, direction, gamma, smooth, obstacles, vortex, xs, ys):
    out = np.empty((xs.shape[0], 2))
    p = np.empty((2, 1))
    for i in range(xs.shape[0]):
        p[0, 0] = xs[i]
        p[1, 0] = ys[i]
        v = _field_unit(path_kind, path_params, direction, gamma, smooth, obstacles, vortex, p)
        out[i, 0] = v[0, 0]
        out[i, 1] = v[1, 0]
    return out


@dataclass(frozen=True)
class VelocityField:
    """The composed field of a path and obstacles.  ``gamma_per_m`` is eq. (36)'s gamma,
    ``speed_m_s`` the gain Kv of eq. (37)."""

    path: CirclePath | LinePath
    obstacles: tuple[Obstacle, ...] = ()
    gamma_per_m: float = 0.4
    speed_m_s: float = 2.0
    options: FieldOptions = field(default_factory=FieldOptions.default)

    def __post_init__(self) -> None:
        rows = [
            (
                o.centre_enu_m[0],
                o.centre_enu_m[1],
                o.radius_m + self.options.margin_m,
                float(o.sense if o.sense != 0 else self.path.direction),
            )
            for o in self.obstacles
        ]
        object.__setattr__(self, "_obstacle_rows", np.array(rows, dtype=float).reshape(-1, 4))
        object.__setattr__(self, "_path_params", self.path.kernel_params())

    def kernel_args(self) -> tuple:
        """The arguments of the compiled field kernels for this field (for compiled callers)."""
        return (
            int(self.path.kind),
            self._path_params,
            float(self.path.direction),
            float(self.gamma_per_m),
            bool(self.options.smooth_blend),
            self._obstacle_rows,
            float(self.options.vortex),
        )

    def unit_jet(self, pos_jet: np.ndarray) -> np.ndarray:
        """Unit field as a jet (2, n) for a position jet (2, n) of Taylor coefficients."""
        return _field_unit(*self.kernel_args(), np.ascontiguousarray(pos_jet, dtype=float))

    def evaluate(self, pos_enu_m, vel_enu_m_s, acc_enu_m_s2, jerk_enu_m_s3) -> FieldSample:
        """V, V', V'', V''' (ENU, shape (4, 2)) at a horizontal position moving with the given
        velocity, acceleration and jerk (each a 2-vector, ENU)."""
        p = np.empty((2, 4))
        p[:, 0] = np.asarray(pos_enu_m, dtype=float)[:2]
        p[:, 1] = np.asarray(vel_enu_m_s, dtype=float)[:2]
        p[:, 2] = 0.5 * np.asarray(acc_enu_m_s2, dtype=float)[:2]
        p[:, 3] = np.asarray(jerk_enu_m_s3, dtype=float)[:2] / 6.0
        v = _field_unit(*self.kernel_args(), p)
        return FieldSample(jets.derivatives(v).T.copy())

    def unit_at(self, pos_enu_m) -> np.ndarray:
        """V at one position (2,)."""
        p = np.asarray(pos_enu_m, dtype=float)[:2].reshape(2, 1).copy()
        return _field_unit(*self.kernel_args(), p)[:, 0].copy()

    def grid(self, xs_m: np.ndarray, ys_m: np.ndarray) -> np.ndarray:
        """V over the grid xs x ys: array (len(ys), len(xs), 2), for plots (Fig. 2 and 4)."""
        gx, gy = np.meshgrid(np.asarray(xs_m, dtype=float), np.asarray(ys_m, dtype=float))
        flat = _field_grid(*self.kernel_args(), gx.ravel().copy(), gy.ravel().copy())
        return flat.reshape(gx.shape + (2,))

    def nearest_clearance_m(self, pos_enu_m) -> tuple[float, int]:
        """Clearance to the nearest obstacle's real wall (not the margin) and its index; (inf, -1)
        without obstacles."""
        if not self.obstacles:
            return float("inf"), -1
        c = [o.clearance_m(pos_enu_m) for o in self.obstacles]
        i = int(np.argmin(c))
        return float(c[i]), i
