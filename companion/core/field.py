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
:class:`LinePath`, :class:`RoundedPolygonPath` (segments and corner arcs) and :class:`EllipsePath`
(the true Euclidean distance, by Newton steps on the closest point's parameter in jet arithmetic)
are the shapes provided, each with where its normal is not continuous and the value it takes
there in its docstring; a new shape is a kernel, a line in :func:`_path_kernel`
and a small class, and nothing else changes.

The attractive field (35) is written without trigonometry (PAPER.md): with F1 = tanh(gamma s / 2),
``F1 V_ac = -tanh(gamma s / 2) n`` and ``V_tg = direction * perp(n)``.

Obstacles, bodies and the options
---------------------------------
Each body bends the field left by the previous ones (eqs. 40-45), furthest first (Remark 1);
"furthest" is by clearance to the body's (field) wall at the present position, ties kept in
the order the obstacles were given.  A body is one obstacle's field disc or, with ``merge_gap_m``,
the convex hull of a group's field discs (:func:`field_bodies`): on an arc of the hull the field
is the cylinder flow of that disc, on a straight wall between two arcs the same formula in the
wall's frame (:func:`_evade_wall`), so the wall condition holds on the whole hull and the field is
continuous across the joins; inside a hull, the hull's own push out of it (the members do not
bend the field again: their walls inside the hull would lead the vehicle into its pockets).
:class:`FieldOptions` holds the improvements on the published field, each a named option;
``FieldOptions.published()`` is the field exactly as published.

``vortex``     a tangential term ``vortex * sense * (r/rho)^4 * perp(xi)/|xi|`` added to each
               obstacle's evasive field: a circulation equal to ``vortex`` at the wall that fades
               within a few radii.  It has no normal component, so the wall condition holds; for
               0 < vortex < 2 it moves both stagnation points of each cylinder off the axis of the
               incoming flow (to sin(theta) = -vortex/2 on the wall), so an exactly head-on
               approach is turned to one side instead of being led into the upstream stagnation
               point, and no closed streamline appears (at 2 and above one would: the vehicle could
               circle the obstacle for ever).  ``sense`` is the obstacle's (default: the way the
               attractive field itself turns round its body, :func:`field_bodies`).
``upstream_vortex`` the circulation's strength where the incoming field meets or runs along the
               wall (n.V <= 0), falling to ``vortex`` where it leaves (n.V >= 0.5)
               (:func:`_circulation`); 0: ``vortex`` everywhere.  On the wall the flow along it is
               ``2 t.V + c sense`` with |t.V| <= 1, so above 2 it never stops on the side where
               the flow comes in: no stagnation point there, beside which the braking slows the
               vehicle to its floor and wind and noise can hold it (random layouts showed vehicles
               held for a minute against the flat walls of large bodies).  Where the flow leaves,
               the circulation is ``vortex`` (< 2), so the flow still leaves the wall and no
               streamline closes round the body.
``margin_m``   the field treats each obstacle as larger by this much (clearance for tracking error).
``wind_margin_m`` how much farther off each body's windward wall the field keeps the vehicle when
               holding station takes the whole lean limit (see "The wind margin" below); the field
               itself holds no wind: :attr:`VelocityField.windward_m` is the margin a flight engages
               with (:func:`companion.core.control.windward_margin_enu_m`).
``smooth_blend`` replaces F2 = 1 - tanh(gamma |s| / 2), whose kink at s = 0 makes the second
               derivative of V jump as the vehicle crosses the path, with F2 = 1 - tanh^2(gamma s/2),
               smooth and equal to 1 on the path.
``merge_gap_m`` obstacles whose field discs overlap or leave a gap narrower than this are flown
               round as one body (None: never; the published field).
``brake_gain_per_s`` the desired velocity is ``Kv W``, W = V times a speed factor in (0.1, 1]
               (:func:`_speed_factor`): the speed at which the obstacles' bending of the field is one
               the law's velocity loop can follow, and by the slowing at stagnation points
               (:func:`_unit_and_slowing`), where W falls to 0 smoothly as an ideal fluid's
               velocity does.  0: W = V (the published field).

The wind margin
---------------
In a wind that takes most of the lean limit to hold against, gusts beyond what is left blow the
vehicle downwind for seconds whatever it asks for: on the emulated PX4 in 4.8 m/s of wind with
0.9 m/s gusts, a vehicle flying upwind away from an obstacle with its tilt on the lean limit
was blown 1.9 m back, 0.36 m into the obstacle's windward wall.  ``VelocityField.windward_m``
(a vector pointing upwind, of length delta) grows every field disc by delta/2 and moves it
delta/2 upwind before the bodies are formed (:func:`field_bodies`): the field's wall stands
delta farther off each windward wall, as far off each leeward wall as before (where the wind
blows the vehicle away from the body), and delta/2 farther beside it.  Growing the discs of a
group alike keeps the same discs on its hull in the same order; a gap between bodies that the
growth narrows below ``merge_gap_m`` joins them, as the margins' own do.

Moving obstacles
----------------
An obstacle may move at a constant velocity u (``Obstacle.velocity_enu_m_s``): its centre is
``c(t) = c0 + u (t - t0)``, t on the field's clock (the autopilot's boot time, s: the samples'
``time_boot_ms``; :meth:`VelocityField.kernel_args` takes it).  The field is then a function of
the position and the time, evaluated on the jet of the position: the body's offset is itself a jet
in time, ``(u (t - t0), u, 0, 0)``, so the relative position ``p - c(t)`` is a jet and everything
after it is the same jet arithmetic (:func:`_relative`); the derivatives stay exact, the
obstacle moving on as the vehicle does.  A moving obstacle is never merged with another (the gap
between them changes): it is its own body.

What a moving cylinder does to the field is the ideal fluid's answer: in the obstacle's frame the
stream is the incoming field less the obstacle's velocity, ``V - sigma`` with ``sigma = u / Kv``
(the field's units); the cylinder flow (42)-(45) of that *relative* stream gives a direction e,
tangent to the wall; the obstacle's own velocity is added back, ``V' = sigma + lam e``, lam > 0
the one that makes |V'| = 1 (eq. 45's normalisation, done in the obstacle's frame:
``lam = sqrt((sigma.e)^2 + 1 - |sigma|^2) - sigma.e``).  Far from the obstacle e is the relative
stream's own direction and V' = V; on its wall ``V' - sigma`` is tangent: the velocity relative
to the obstacle does not close the gap.  The braking and the slowing at stagnation points scale
the velocity *relative to the closest body* (:func:`_slowed`: ``W = sigma + f (V - sigma)``,
sigma that body's, 0 for a fixed one), so for the velocity actually commanded, ``Kv W``, the
wall condition holds in the obstacle's frame whatever f: ``(Kv W - u).n = 0`` on the closest
body's wall (as for fixed bodies, the walls of bodies further away hold it only approximately).
At a stagnation point of the relative flow the vehicle moves with the obstacle.  |W| <= 1
everywhere (a segment from sigma, inside the unit disc, to the unit circle), so the speed asked
for never exceeds Kv, which the mission checks already hold to the speed and lean limits.

An obstacle too fast cannot be evaded: the relative stream's speed is at least ``1 - |sigma|``
and the vehicle needs it to get round.  ``MOVING_SHARE`` (0.5): an obstacle must move slower
than half the field's speed (the loader names the file, line and field; the field raises
ValueError).  At half, the vehicle keeps at least half its path speed relative to the obstacle
whichever way it comes, the relative flow is never slower than the braking floor would make a
fixed obstacle's, and lam stays above 1/2, away from the zero where the normalisation in the
obstacle's frame would lose its direction.

Singular places (each has a defined value; none raises, none returns NaN)
-----------------------------------------------------------------------
* Circle centre: the normal is undefined; within 1e-9 m of the centre ``n = (1, 0)`` (east) with
  zero derivatives, so the field there points east-ward off the centre (any direction is as good).
* Obstacle centre (within 1e-9 m): that obstacle leaves the field unchanged.
* Inside an obstacle's (field) radius: the wall's tangential field plus an outward push growing
  from zero at the wall, ``2 (V - (n.V) n) + c*sense*perp(n) + 4 (1 - rho/r) n`` (c the
  circulation); continuous
  with the outside field at the wall.
* Stagnation points (the evasive vector of one obstacle shorter than 1e-9): the field takes the
  wall tangent ``sense * perp(n)`` with zero derivatives there.  Near a stagnation point the
  derivatives are large; the controller's saturations and the lean limit bound the response.
* Two bodies swapping places in the furthest-to-closest order: the composed field jumps (the
  composition does not commute); the order is re-evaluated at every call, ties broken by index.
* Overlapping obstacles: one body with ``merge_gap_m`` set; in the published field each bends the
  field in turn, and between them the wall condition holds only for the closer one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Protocol

import math

import numba
import numpy as np

from companion.core import jets

_EPS_M = 1e-9
_jit = numba.njit(cache=True)


# --- paths ----------------------------------------------------------------------------------------


@_jit
def _at(x: float, y: float):
    """The position jet of a point standing still: (x, y), zero derivatives (order
    ``jets.ORDER``, as the controller's jets: one compiled field serves both)."""
    return jets.constant2(x, y, jets.ZERO)


@_jit
def _circle_kernel(params: np.ndarray, p):
    """Circle with params (cx, cy, r): s = |p - c| - r, n = (p - c)/|p - c| (outward)."""
    xi = jets.sub2(p, jets.constant2(params[0], params[1], p[0]))
    dist0 = math.sqrt(xi[0][0] ** 2 + xi[1][0] ** 2)
    if dist0 < _EPS_M:
        return jets.constant(-params[2], p[0]), jets.constant2(1.0, 0.0, p[0])
    dist = jets.norm2(xi)
    return jets.sub(dist, jets.constant(params[2], p[0])), jets.scale2(jets.recip(dist), xi)


@_jit
def _line_kernel(params: np.ndarray, p):
    """Line through (ax, ay) with unit direction (dx, dy): n = (dy, -dx) is the right-hand normal,
    s = (p - a).n; travel is along +d (direction +1)."""
    s = jets.sub(jets.scale(jets.sub(p[0], jets.constant(params[0], p[0])), params[3]),
                 jets.scale(jets.sub(p[1], jets.constant(params[1], p[0])), params[2]))
    return s, jets.constant2(params[3], -params[2], p[0])


@_jit
def _polygon_piece(params: np.ndarray, x: float, y: float) -> int:
    """The piece of a rounded polygon (rows of :meth:`RoundedPolygonPath.kernel_params`) whose
    closest point to (x, y) is nearest: among the pieces whose own closest point lies within them
    (the foot on a segment, the angle within an arc's sweep), the nearest, segments before arcs
    and earlier before later at equal distance.  The boundary is tangent-continuous, so its
    closest point is always within some piece (at a join, within both)."""
    count = int(params[0])
    best, best_d = -1, 1e300
    for arcs in range(2):
        for i in range(count):
            r = params[1 + 8 * i: 9 + 8 * i]
            if r[0] != float(arcs):
                continue
            if arcs == 0:
                ex, ey = r[3] - r[1], r[4] - r[2]
                foot = ((x - r[1]) * ex + (y - r[2]) * ey) / (r[7] * r[7])
                if foot < -1e-12 or foot > 1.0 + 1e-12:
                    continue
                d = abs((x - r[1]) * r[5] + (y - r[2]) * r[6])
            else:
                wx, wy = x - r[1], y - r[2]
                dist = math.hypot(wx, wy)
                if dist < _EPS_M:
                    continue
                at = ((math.atan2(wy, wx) - r[4]) * (1.0 if r[5] > 0.0 else -1.0)) % (2.0 * math.pi)
                if at > abs(r[5]) + 1e-12 and at < 2.0 * math.pi - 1e-12:
                    continue
                d = abs(dist - r[3])
            if d < best_d:
                best, best_d = i, d
    if best >= 0:
        return best
    # not reached for a valid polygon (rounding at a join): the nearest end of a piece
    for i in range(count):
        r = params[1 + 8 * i: 9 + 8 * i]
        if r[0] == 0.0:
            d = min(math.hypot(x - r[1], y - r[2]), math.hypot(x - r[3], y - r[4]))
            if d < best_d:
                best, best_d = i, d
    return best


@_jit
def _polygon_kernel(params: np.ndarray, p):
    """Rounded polygon (:class:`RoundedPolygonPath`): the nearest piece's signed distance and
    outward normal, ``(p - a).n`` with n constant on a segment, ``+-(|p - c| - R)`` and
    ``+-(p - c)/|p - c|`` on an arc (+ round a convex corner, - round a concave one)."""
    r = params[1 + 8 * _polygon_piece(params, p[0][0], p[1][0]):]
    if r[0] == 0.0:
        s = jets.add(jets.scale(jets.sub(p[0], jets.constant(r[1], p[0])), r[5]),
                     jets.scale(jets.sub(p[1], jets.constant(r[2], p[0])), r[6]))
        return s, jets.constant2(r[5], r[6], p[0])
    orient = 1.0 if r[5] > 0.0 else -1.0
    xi = jets.sub2(p, jets.constant2(r[1], r[2], p[0]))
    dist = jets.norm2(xi)
    return jets.scale(jets.sub(dist, jets.constant(r[3], p[0])), orient), jets.scale2(jets.scale(jets.recip(dist), orient), xi)


@_jit
def _ellipse_closest(a: float, b: float, u: float, v: float) -> float:
    """Parameter t of the point (a cos t, b sin t) of the ellipse (a >= b > 0) closest to (u, v),
    in its own frame: D. Eberly, "Distance from a point to an ellipse" (Geometric Tools, 2013),
    the root of a monotone function by bisection, in the first quadrant and mirrored back.  On the
    major axis inside the evolute (|u| < (a^2 - b^2)/a, v = 0) two points are closest: the one
    with sin t > 0 is taken."""
    y0, y1 = abs(u), abs(v)
    if y1 > 0.0:
        if y0 > 0.0:
            z0, z1 = y0 / a, y1 / b
            r0 = (a / b) ** 2
            lo, hi = z1 - 1.0, math.sqrt((r0 * z0) ** 2 + z1 * z1) - 1.0
            if abs(z0 * z0 + z1 * z1 - 1.0) < 1e-15:
                lo = hi = 0.0
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if mid == lo or mid == hi:
                    break
                g = (r0 * z0 / (mid + r0)) ** 2 + (z1 / (mid + 1.0)) ** 2 - 1.0
                if g > 0.0:
                    lo = mid
                else:
                    hi = mid
            sm = 0.5 * (lo + hi)
            x0, x1 = r0 * y0 / (sm + r0), y1 / (sm + 1.0)
        else:
            x0, x1 = 0.0, b
    else:
        if y0 < (a * a - b * b) / a:
            x0 = a * a * y0 / (a * a - b * b)
            x1 = b * math.sqrt(max(0.0, 1.0 - (x0 / a) ** 2))
        else:
            x0, x1 = a, 0.0
    return math.atan2(math.copysign(x1, 1.0 if v >= 0.0 else -1.0) / b, math.copysign(x0, 1.0 if u >= 0.0 else -1.0) / a)


_ELLIPSE_NEWTON_STEPS = 3  # each doubles the Taylor coefficients that are exact: 1 -> 2 -> 4 -> 8


@_jit
def _ellipse_parameter_jet(params: np.ndarray, p):
    """(t, u, v) as jets: u, v the position in the ellipse's frame (along the major and the minor
    axis) and t the closest point's parameter, refined from :func:`_ellipse_closest` by Newton
    steps on f(t) = (a^2 - b^2) sin t cos t - u a sin t + v b cos t = 0 in jet arithmetic.  Where
    f'(t) vanishes (the centres of curvature at the ends of the axes: the evolute's cusps, and
    a circle's centre) t is held with zero derivatives."""
    a, b, ch, sh = params[2], params[3], params[4], params[5]
    dx = jets.sub(p[0], jets.constant(params[0], p[0]))
    dy = jets.sub(p[1], jets.constant(params[1], p[0]))
    u = jets.add(jets.scale(dx, ch), jets.scale(dy, sh))
    v = jets.sub(jets.scale(dy, ch), jets.scale(dx, sh))
    t = jets.constant(_ellipse_closest(a, b, u[0], v[0]), p[0])
    k = a * a - b * b
    st, ct = jets.sincos(t)
    slope = k * (ct[0] ** 2 - st[0] ** 2) - u[0] * a * ct[0] - v[0] * b * st[0]
    if abs(slope) < 1e-9 * a * a:
        return t, u, v
    for _ in range(_ELLIPSE_NEWTON_STEPS):
        st, ct = jets.sincos(t)
        f = jets.add(jets.sub(jets.scale(jets.mul(st, ct), k), jets.scale(jets.mul(u, st), a)), jets.scale(jets.mul(v, ct), b))
        df = jets.sub(jets.sub(jets.scale(jets.sub(jets.mul(ct, ct), jets.mul(st, st)), k), jets.scale(jets.mul(u, ct), a)),
                      jets.scale(jets.mul(v, st), b))
        t = jets.sub(t, jets.div(f, df))
    return t, u, v


@_jit
def _ellipse_kernel(params: np.ndarray, p):
    """Ellipse (:class:`EllipsePath`, params cx, cy, a, b, cos h, sin h): with q(t) the closest
    point and m its outward unit normal (b cos t, a sin t)/|.|, s = (p - q).m (the Euclidean signed
    distance: p - q is along m) and n = m, turned into ENU."""
    a, b, ch, sh = params[2], params[3], params[4], params[5]
    t, u, v = _ellipse_parameter_jet(params, p)
    st, ct = jets.sincos(t)
    m = jets.normalize2(jets.vector(jets.scale(ct, b), jets.scale(st, a)))
    s = jets.add(jets.mul(jets.sub(u, jets.scale(ct, a)), m[0]), jets.mul(jets.sub(v, jets.scale(st, b)), m[1]))
    normal = jets.vector(jets.sub(jets.scale(m[0], ch), jets.scale(m[1], sh)),
                         jets.add(jets.scale(m[0], sh), jets.scale(m[1], ch)))
    return s, normal


_CIRCLE, _LINE, _POLYGON, _ELLIPSE = 0, 1, 2, 3


@_jit
def _path_kernel(kind: int, params: np.ndarray, p):
    """The path kernels by kind; a new shape adds its kernel here and a class below."""
    if kind == _CIRCLE:
        return _circle_kernel(params, p)
    if kind == _POLYGON:
        return _polygon_kernel(params, p)
    if kind == _ELLIPSE:
        return _ellipse_kernel(params, p)
    return _line_kernel(params, p)


@_jit
def _path_distances(kind: int, params: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    out = np.empty(xs.shape[0])
    for i in range(xs.shape[0]):
        out[i] = _path_kernel(kind, params, _at(xs[i], ys[i]))[0][0]
    return out


class Path(Protocol):
    """What the field needs of a path (see the module docstring)."""

    kind: int
    direction: float

    def kernel_params(self) -> np.ndarray: ...


class _PathQueries:
    """Closest point, tangent and signed distance, derived once from a path's kernel; and, for a
    closed path, what the checks, the lap count and the plots use: its length, points along it
    and the counter-clockwise arc length of the closest point (each shape gives ``length_m``,
    ``points_enu_m`` and ``ccw_arc_length_m``)."""

    closed = True

    def signed_distance_m(self, pos_enu_m) -> float:
        s, _ = _path_kernel(self.kind, self.kernel_params(), _at(float(pos_enu_m[0]), float(pos_enu_m[1])))
        return float(s[0])

    def signed_distances_m(self, points_enu_m) -> np.ndarray:
        """:meth:`signed_distance_m` of many points (N, 2) at once."""
        pts = np.asarray(points_enu_m, dtype=float).reshape(-1, 2)
        return _path_distances(self.kind, self.kernel_params(), np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]))

    def ccw_arc_lengths_m(self, points_enu_m) -> np.ndarray:
        """``ccw_arc_length_m`` of many points (N, 2)."""
        return np.array([self.ccw_arc_length_m(p) for p in np.asarray(points_enu_m, dtype=float).reshape(-1, 2)])

    def normal(self, pos_enu_m) -> np.ndarray:
        _, n = _path_kernel(self.kind, self.kernel_params(), _at(float(pos_enu_m[0]), float(pos_enu_m[1])))
        return np.array((n[0][0], n[1][0]))

    def closest_point_enu_m(self, pos_enu_m) -> np.ndarray:
        p = np.asarray(pos_enu_m, dtype=float)[:2]
        return p - self.signed_distance_m(p) * self.normal(p)

    def tangent(self, pos_enu_m) -> np.ndarray:
        n = self.normal(pos_enu_m)
        return self.direction * np.array([-n[1], n[0]])

    def reach_m(self, point_enu_m=(0.0, 0.0)) -> float:
        """The largest distance from a point to the (closed) path."""
        pts = self.points_enu_m(int(max(720.0, min(200_000.0, self.length_m() / 0.05))))
        return float(np.hypot(pts[:, 0] - point_enu_m[0], pts[:, 1] - point_enu_m[1]).max())

    def meta(self) -> dict:
        """The path as plain data (flight log metadata); :func:`path_from_meta` rebuilds it."""
        out = {"kind": self.shape}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = [list(v) for v in value] if f.name == "vertices_enu_m" else (list(value) if isinstance(value, tuple) else value)
        return out


@dataclass(frozen=True)
class CirclePath(_PathQueries):
    """Circle of eqs. (25)-(31): centre (east, north) in metres, radius, sense of travel seen from
    above (counter-clockwise in the paper)."""

    centre_enu_m: tuple[float, float]
    radius_m: float
    clockwise: bool = False
    kind = _CIRCLE
    shape = "circle"

    @property
    def direction(self) -> float:
        return -1.0 if self.clockwise else 1.0

    def kernel_params(self) -> np.ndarray:
        return np.array([self.centre_enu_m[0], self.centre_enu_m[1], self.radius_m], dtype=float)

    @property
    def min_turn_radius_m(self) -> float:
        return self.radius_m

    def length_m(self) -> float:
        return 2.0 * math.pi * self.radius_m

    def reach_m(self, point_enu_m=(0.0, 0.0)) -> float:
        return math.dist(point_enu_m, self.centre_enu_m) + self.radius_m

    def points_enu_m(self, count: int) -> np.ndarray:
        """``count`` points evenly spaced along the circle (N, 2), counter-clockwise from east."""
        angle = np.linspace(0.0, 2.0 * math.pi, count, endpoint=False)
        return np.column_stack((self.centre_enu_m[0] + self.radius_m * np.cos(angle),
                                self.centre_enu_m[1] + self.radius_m * np.sin(angle)))

    def ccw_arc_length_m(self, pos_enu_m) -> float:
        return float(self.ccw_arc_lengths_m(np.asarray(pos_enu_m, dtype=float)[:2])[0])

    def ccw_arc_lengths_m(self, points_enu_m) -> np.ndarray:
        pts = np.asarray(points_enu_m, dtype=float).reshape(-1, 2)
        angle = np.arctan2(pts[:, 1] - self.centre_enu_m[1], pts[:, 0] - self.centre_enu_m[0])
        return np.mod(angle, 2.0 * math.pi) * self.radius_m


@dataclass(frozen=True)
class LinePath(_PathQueries):
    """Straight line through a point, travelled along a heading (ENU, counter-clockwise from east)."""

    point_enu_m: tuple[float, float]
    heading_enu_rad: float
    kind = _LINE
    shape = "line"
    direction = 1.0
    closed = False

    def kernel_params(self) -> np.ndarray:
        return np.array(
            [self.point_enu_m[0], self.point_enu_m[1], np.cos(self.heading_enu_rad), np.sin(self.heading_enu_rad)]
        )


def _cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _segments_cross(p1, p2, q1, q2) -> bool:
    """Whether segments p1p2 and q1q2 meet (touching counts)."""
    d1, d2 = _cross(p2 - p1, q1 - p1), _cross(p2 - p1, q2 - p1)
    d3, d4 = _cross(q2 - q1, p1 - q1), _cross(q2 - q1, p2 - q1)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 * d2 < 0 and d3 * d4 < 0:
        return True

    def on(a, b, c, d):
        return abs(d) < 1e-12 and min(a[0], b[0]) - 1e-12 <= c[0] <= max(a[0], b[0]) + 1e-12 and \
            min(a[1], b[1]) - 1e-12 <= c[1] <= max(a[1], b[1]) + 1e-12

    return on(p1, p2, q1, d1) or on(p1, p2, q2, d2) or on(q1, q2, p1, d3) or on(q1, q2, p2, d4)


def rounded_polygon_problems(vertices_enu_m, corner_radius_m: float) -> list[tuple[int | None, str]]:
    """Why a polygon cannot be rounded into a path: (vertex index or None, message) for fewer than
    3 vertices, a zero-length edge, an edge turning back on itself, edges crossing (a simple
    polygon is needed, convex or not), and an edge too short to hold the arcs of its two corners
    (each takes ``R tan(turn / 2)`` of it).  Empty when it can."""
    v = [np.asarray(p, dtype=float) for p in vertices_enu_m]
    count = len(v)
    if count < 3:
        return [(None, f"has {count} vertices: a polygon needs at least 3")]
    problems: list[tuple[int | None, str]] = []
    for i in range(count):
        if np.hypot(*(v[(i + 1) % count] - v[i])) < 1e-6:
            problems.append((i, f"vertices[{i}] and vertices[{(i + 1) % count}] coincide: an edge needs a length"))
    if problems:
        return problems
    for i in range(count):
        for j in range(i + 1, count):
            if j == i + 1 or (i == 0 and j == count - 1):
                continue
            if _segments_cross(v[i], v[(i + 1) % count], v[j], v[(j + 1) % count]):
                problems.append((j, f"edge {j}-{(j + 1) % count} crosses edge {i}-{(i + 1) % count}: the polygon "
                                    "must not intersect itself (convex or not, a simple polygon)"))
    if problems:
        return problems
    turns = _turns(v)
    for i in range(count):
        if abs(abs(turns[i]) - math.pi) < 1e-9:
            problems.append((i, f"vertices[{i}]: the edges turn back on themselves there"))
    if problems:
        return problems
    for i in range(count):
        j = (i + 1) % count
        length = float(np.hypot(*(v[j] - v[i])))
        need = corner_radius_m * (math.tan(abs(turns[i]) / 2.0) + math.tan(abs(turns[j]) / 2.0))
        if need > length + 1e-9:
            fit = length / (math.tan(abs(turns[i]) / 2.0) + math.tan(abs(turns[j]) / 2.0))
            problems.append((j, f"edge vertices[{i}]-vertices[{j}] is {length:.4g} m long, too short to hold the arcs "
                                f"of corner_radius_m {corner_radius_m:.4g} m at both its ends (they take {need:.4g} m); "
                                f"lengthen it or make the corner radius <= {math.floor(fit * 100) / 100:g} m"))
    return problems


def _turns(v: list[np.ndarray]) -> list[float]:
    """The turn of the boundary at each vertex, radians in (-pi, pi] (positive: left)."""
    count = len(v)
    out = []
    for i in range(count):
        d_in, d_out = v[i] - v[i - 1], v[(i + 1) % count] - v[i]
        out.append(math.atan2(_cross(d_in, d_out), float(d_in @ d_out)))
    return out


@dataclass(frozen=True)
class RoundedPolygonPath(_PathQueries):
    """A closed polygon (vertices east, north in metres, in either order; simple, convex or not)
    with every corner rounded by an arc of ``corner_radius_m`` tangent to both its edges; travelled
    counter-clockwise seen from above unless ``clockwise``.

    The boundary is a chain of segments and arcs, tangent-continuous, so s and n are continuous
    across every join; s is the true signed distance (positive outside).  The curvature is not
    continuous there (0 on a segment, 1/R on an arc), so n's spatial rate of change, and with it
    the field's second and higher time derivatives, jump where the vehicle crosses the normal
    line through a join; each side's jets are exact.  The normal is not
    continuous on the medial axis, where two pieces are equally near: inside the polygon (the
    bisectors of its corners and beyond) and outside a concave corner (beyond the arc's centre);
    there the nearest piece first in order (segments before arcs) gives n.  At an arc's centre
    (its points all equally near) the segments either side, equally near, give n: never NaN."""

    vertices_enu_m: tuple[tuple[float, float], ...]
    corner_radius_m: float
    clockwise: bool = False
    kind = _POLYGON
    shape = "rounded_polygon"

    def __post_init__(self) -> None:
        problems = rounded_polygon_problems(self.vertices_enu_m, self.corner_radius_m)
        if problems:
            raise ValueError("; ".join(m for _, m in problems))
        v = [np.asarray(p, dtype=float) for p in self.vertices_enu_m]
        area = sum(_cross(v[i - 1], v[i]) for i in range(len(v)))
        if area < 0.0:
            v = v[::-1]  # counter-clockwise inside
        turns = _turns(v)
        rows, lengths = [], []
        count = len(v)
        for i in range(count):
            j = (i + 1) % count
            d_in = (v[i] - v[i - 1]) / np.hypot(*(v[i] - v[i - 1]))
            d_out = (v[j] - v[i]) / np.hypot(*(v[j] - v[i]))
            left = np.array([-d_in[1], d_in[0]])
            r = self.corner_radius_m
            phi = turns[i]
            if abs(phi) > 1e-12 and r > 0.0:
                start = v[i] - d_in * r * math.tan(abs(phi) / 2.0)
                centre = start + (left if phi > 0 else -left) * r
                radial = (start - centre) / r
                rows.append([1.0, centre[0], centre[1], r, math.atan2(radial[1], radial[0]), phi, 0.0, 0.0])
                lengths.append(r * abs(phi))
            a = v[i] + d_out * r * math.tan(abs(phi) / 2.0)
            d_next = (v[(j + 1) % count] - v[j]) / np.hypot(*(v[(j + 1) % count] - v[j]))
            b = v[j] - d_out * r * math.tan(abs(math.atan2(_cross(d_out, d_next), float(d_out @ d_next))) / 2.0)
            length = float(np.hypot(*(b - a)))
            if length > 1e-9:
                rows.append([0.0, a[0], a[1], b[0], b[1], d_out[1], -d_out[0], length])
                lengths.append(length)
        object.__setattr__(self, "_rows", np.array(rows, dtype=float))
        object.__setattr__(self, "_starts_m", np.concatenate(([0.0], np.cumsum(lengths))))
        object.__setattr__(self, "_params", np.concatenate(([float(len(rows))], np.ravel(rows))))

    @property
    def direction(self) -> float:
        return -1.0 if self.clockwise else 1.0

    def kernel_params(self) -> np.ndarray:
        """(count, rows of 8): a segment ``0, ax, ay, bx, by, nx, ny, length`` (n outward), an arc
        ``1, cx, cy, R, start angle, sweep, 0, 0`` (the angle of the radius to its first point and
        the signed angle it turns through: > 0 round a convex corner), counter-clockwise."""
        return self._params

    @property
    def min_turn_radius_m(self) -> float:
        return self.corner_radius_m

    def length_m(self) -> float:
        return float(self._starts_m[-1])

    def _point_at(self, i: int, along_m: float) -> np.ndarray:
        r = self._rows[i]
        if r[0] == 0.0:
            return r[1:3] + (r[3:5] - r[1:3]) * (along_m / r[7])
        angle = r[4] + math.copysign(along_m / r[3], r[5])
        return r[1:3] + r[3] * np.array([math.cos(angle), math.sin(angle)])

    def points_enu_m(self, count: int) -> np.ndarray:
        """``count`` points evenly spaced along the boundary (N, 2), counter-clockwise."""
        at = np.linspace(0.0, self.length_m(), count, endpoint=False)
        idx = np.clip(np.searchsorted(self._starts_m, at, side="right") - 1, 0, len(self._rows) - 1)
        return np.array([self._point_at(int(i), float(a - self._starts_m[i])) for i, a in zip(idx, at)])

    def ccw_arc_length_m(self, pos_enu_m) -> float:
        i = _polygon_piece(self._params, float(pos_enu_m[0]), float(pos_enu_m[1]))
        r = self._rows[i]
        if r[0] == 0.0:
            along = float(np.clip((np.asarray(pos_enu_m[:2]) - r[1:3]) @ (r[3:5] - r[1:3]) / r[7], 0.0, r[7]))
        else:
            at = ((math.atan2(pos_enu_m[1] - r[2], pos_enu_m[0] - r[1]) - r[4]) * math.copysign(1.0, r[5])) % (2 * math.pi)
            along = r[3] * (at if at <= abs(r[5]) + 1e-9 else 0.0)
        return float(self._starts_m[i]) + along


@dataclass(frozen=True)
class EllipsePath(_PathQueries):
    """Ellipse: centre (east, north) metres, semi-axes ``semi_major_m >= semi_minor_m > 0``, the
    major axis at ``major_heading_enu_rad`` (ENU, counter-clockwise from east), travelled
    counter-clockwise seen from above unless ``clockwise``.

    s is the Euclidean signed distance (positive outside) and n the outward normal at the closest
    point, from the closest point's parameter (:func:`_ellipse_parameter_jet`), not an algebraic
    approximation.  The normal is not continuous on the segment of the major axis between the
    centres of curvature of its ends (``|u| < (a^2 - b^2)/a`` inside): there the closest point on
    the side the minor axis points to (sin t > 0; the minor axis is the major turned a quarter
    counter-clockwise) gives n (at the centre: the outward normal at the minor axis' end); at those two centres of
    curvature the derivatives of n are unbounded and are taken as zero: never NaN."""

    centre_enu_m: tuple[float, float]
    semi_major_m: float
    semi_minor_m: float
    major_heading_enu_rad: float = 0.0
    clockwise: bool = False
    kind = _ELLIPSE
    shape = "ellipse"

    def __post_init__(self) -> None:
        if not self.semi_major_m >= self.semi_minor_m > 0.0:
            raise ValueError(f"need semi_major_m >= semi_minor_m > 0, got {self.semi_major_m} and {self.semi_minor_m}")
        t = np.linspace(0.0, 2.0 * math.pi, 4097)
        speed = np.hypot(self.semi_major_m * np.sin(t), self.semi_minor_m * np.cos(t))
        arc = np.concatenate(([0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))))
        object.__setattr__(self, "_arc_table", (t, arc))

    @property
    def direction(self) -> float:
        return -1.0 if self.clockwise else 1.0

    def kernel_params(self) -> np.ndarray:
        return np.array([self.centre_enu_m[0], self.centre_enu_m[1], self.semi_major_m, self.semi_minor_m,
                         math.cos(self.major_heading_enu_rad), math.sin(self.major_heading_enu_rad)])

    @property
    def min_turn_radius_m(self) -> float:
        """The smallest radius of curvature, b^2 / a, at the ends of the major axis."""
        return self.semi_minor_m ** 2 / self.semi_major_m

    def length_m(self) -> float:
        return float(self._arc_table[1][-1])

    def _at(self, t: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.major_heading_enu_rad), math.sin(self.major_heading_enu_rad)
        x, y = self.semi_major_m * np.cos(t), self.semi_minor_m * np.sin(t)
        return np.column_stack((self.centre_enu_m[0] + c * x - s * y, self.centre_enu_m[1] + s * x + c * y))

    def points_enu_m(self, count: int) -> np.ndarray:
        """``count`` points evenly spaced in arc length along the ellipse (N, 2), counter-clockwise."""
        t, arc = self._arc_table
        return self._at(np.interp(np.linspace(0.0, arc[-1], count, endpoint=False), arc, t))

    def ccw_arc_length_m(self, pos_enu_m) -> float:
        t = _ellipse_parameter_jet(self.kernel_params(), _at(float(pos_enu_m[0]), float(pos_enu_m[1])))[0][0] % (2.0 * math.pi)
        table_t, arc = self._arc_table
        return float(np.interp(t, table_t, arc))


_SHAPES = {cls.shape: cls for cls in (CirclePath, LinePath, RoundedPolygonPath, EllipsePath)}


def path_from_meta(meta: dict):
    """The path of :meth:`_PathQueries.meta` (a flight log's metadata)."""
    cls = _SHAPES[meta["kind"]]
    args = {}
    for f in dataclasses.fields(cls):
        if f.name in meta:
            value = meta[f.name]
            if f.name == "vertices_enu_m":
                value = tuple(tuple(v) for v in value)
            elif isinstance(value, list):
                value = tuple(value)
            args[f.name] = value
    return cls(**args)


# --- obstacles and options ------------------------------------------------------------------------


@dataclass(frozen=True)
class Follow:
    """Another MAVLink system an obstacle follows: by ``system_id`` (its GLOBAL_POSITION_INT) or by
    ``icao_address`` (the ADSB_VEHICLE the autopilot relays); exactly one is set."""

    system_id: int | None = None
    icao_address: int | None = None

    def __str__(self) -> str:
        return f"system {self.system_id}" if self.system_id is not None else f"ICAO {self.icao_address:06X}"


@dataclass(frozen=True)
class Obstacle:
    """Virtual cylindrical obstacle: centre (east, north) metres, radius metres.  ``sense`` of the
    vortex option: +1 counter-clockwise, -1 clockwise, 0 = chosen by :func:`field_bodies`.  A moving
    one has a constant ``velocity_enu_m_s``: its centre is ``centre_enu_m`` at ``t0_s`` (the
    field's clock) and ``centre_enu_m + v (t - t0_s)`` at t (:meth:`centre_at`)."""

    centre_enu_m: tuple[float, float]
    radius_m: float
    name: str = ""
    sense: int = 0
    velocity_enu_m_s: tuple[float, float] = (0.0, 0.0)
    t0_s: float = 0.0
    follow: Follow | None = None  # its centre, velocity and t0 come from that system's reports

    @property
    def moving(self) -> bool:
        return self.velocity_enu_m_s[0] != 0.0 or self.velocity_enu_m_s[1] != 0.0

    def centre_at(self, time_s: float | None = None) -> tuple[float, float]:
        """The centre at ``time_s`` (the field's clock: the autopilot's boot time, s): ``c0 + v (t -
        t0)``; ``centre_enu_m`` itself for a fixed obstacle or with no time."""
        if not self.moving or time_s is None:
            return self.centre_enu_m
        dt = float(time_s) - self.t0_s
        return (self.centre_enu_m[0] + self.velocity_enu_m_s[0] * dt, self.centre_enu_m[1] + self.velocity_enu_m_s[1] * dt)

    def clearance_m(self, pos_enu_m, time_s: float | None = None) -> float:
        """Distance from a point to the obstacle's wall (negative inside), at ``time_s`` for a
        moving obstacle (:meth:`centre_at`)."""
        p = np.asarray(pos_enu_m, dtype=float)[:2]
        c = self.centre_at(time_s)
        return float(np.hypot(p[0] - c[0], p[1] - c[1]) - self.radius_m)


@dataclass(frozen=True)
class FieldOptions:
    """Named improvements on the published field (see the module docstring)."""

    vortex: float = 0.0
    margin_m: float = 0.0
    smooth_blend: bool = False
    merge_gap_m: float | None = None
    brake_gain_per_s: float = 0.0
    upstream_vortex: float = 0.0
    wind_margin_m: float = 0.0

    @classmethod
    def published(cls) -> "FieldOptions":
        """The field exactly as published: eqs. (35) and (42)-(45), nothing added."""
        return cls()

    @classmethod
    def default(cls) -> "FieldOptions":
        """flowpilot's default; the README compares it with the published field."""
        return cls(vortex=1.5, margin_m=1.0, smooth_blend=False, merge_gap_m=1.5, brake_gain_per_s=0.5, upstream_vortex=2.5,
                   wind_margin_m=1.0)

    @property
    def circulates(self) -> bool:
        """Whether the bodies have a vortex (``vortex`` or ``upstream_vortex``), so a sense."""
        return self.vortex != 0.0 or self.upstream_vortex > 0.0


@dataclass(frozen=True)
class Body:
    """What the field flies round: one obstacle, or a group of obstacles merged into one.

    One obstacle's body is its field disc (radius + margin).  A group's is the convex hull of its
    members' field discs: arcs of the discs on the hull (``hull``, counter-clockwise) joined by
    the straight walls tangent to consecutive ones.  ``centre_enu_m`` and ``radius_m`` are the
    disc itself, or for a group a circle enclosing the hull (for drawing and quick tests only).
    ``members`` are the indices of the obstacles it stands for, ``member_radii_m`` their field
    radii (the same order); ``hull`` the indices (into ``members``) of the discs on the hull."""

    centre_enu_m: tuple[float, float]
    radius_m: float
    members: tuple[int, ...]
    member_radii_m: tuple[float, ...]
    sense: float
    member_centres_enu_m: tuple[tuple[float, float], ...] = ()
    hull: tuple[int, ...] = (0,)
    velocity_enu_m_s: tuple[float, float] = (0.0, 0.0)  # a moving obstacle's (its body is its own disc)
    t0_s: float = 0.0

    @property
    def merged(self) -> bool:
        return len(self.members) > 1

    def hull_features(self) -> np.ndarray:
        """The hull as rows (cx, cy, r, nx, ny, ax, ay, bx, by): disc k on the hull and the wall
        from it to the next, with outward normal n, from a on disc k to b on the next."""
        centres = [np.array(c, dtype=float) for c in (self.member_centres_enu_m or (self.centre_enu_m,))]
        radii = list(self.member_radii_m) if self.member_centres_enu_m else [self.radius_m]
        return _hull_features([(centres[i], radii[i]) for i in self.hull])

    def perimeter_m(self) -> float:
        """Length of the body's wall: its arcs and straight walls."""
        rows = self.hull_features()
        if rows.shape[0] == 1:
            return 2.0 * math.pi * float(rows[0, 2])
        total = 0.0
        for k in range(rows.shape[0]):
            prev = rows[k - 1]
            turn = (math.atan2(rows[k, 4], rows[k, 3]) - math.atan2(prev[4], prev[3])) % (2.0 * math.pi)
            total += float(rows[k, 2]) * turn + float(np.hypot(*(rows[k, 7:9] - rows[k, 5:7])))
        return total

    def clearance_m(self, pos_enu_m) -> float:
        """Signed distance from a point to the body's wall (negative inside)."""
        return float(self.clearances_m(np.asarray(pos_enu_m, dtype=float)[:2].reshape(1, 2))[0])

    def clearances_m(self, points_enu_m: np.ndarray) -> np.ndarray:
        """:meth:`clearance_m` of many points (N, 2) at once."""
        pts = np.asarray(points_enu_m, dtype=float).reshape(-1, 2)
        return _hull_clearances(self.hull_features(), np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]))


def _tangent_normal(a: tuple[np.ndarray, float], b: tuple[np.ndarray, float]) -> np.ndarray | None:
    """Outward normal of the wall tangent to discs a and b with both on its left going from a to b
    (None when one disc holds the other)."""
    (ca, ra), (cb, rb) = a, b
    d = cb - ca
    length = float(np.hypot(*d))
    if length <= abs(ra - rb) + 1e-12:
        return None
    u = d / length
    k = (ra - rb) / length
    right = np.array([u[1], -u[0]])
    return k * u + math.sqrt(max(0.0, 1.0 - k * k)) * right


def _hull_order(discs: list[tuple[np.ndarray, float]]) -> list[int]:
    """Indices of the discs on the convex hull of the discs, counter-clockwise, one per arc: a disc
    may bound the hull in two or more places (a large disc with smaller ones beside it, north and
    south), and one that is no single disc's may lie wholly inside the hull of the others.

    The hull's outward normal turns once round; at each direction the hull's point is on the
    disc reaching furthest that way, and that disc changes from i to j where the wall tangent to
    both (:func:`_tangent_normal`) has that normal.  Starting from the disc reaching furthest
    east, the next disc is the one whose wall comes first counter-clockwise (collinear discs on one
    wall: the furthest), until the normal is back east."""
    n = len(discs)

    def holds(j: int, i: int) -> bool:  # disc j holds disc i
        return float(np.hypot(*(discs[i][0] - discs[j][0]))) + discs[i][1] <= discs[j][1] + 1e-12

    keep = [i for i in range(n) if not any(j != i and holds(j, i) and (not holds(i, j) or j < i) for j in range(n))]
    if len(keep) == 1:
        return keep
    start = max(keep, key=lambda i: (discs[i][0][0] + discs[i][1], discs[i][1]))
    order, current, turned = [start], start, 0.0
    for _ in range(4 * len(keep)):
        best, best_turn, best_length = None, math.inf, -1.0
        for j in keep:
            if j == current:
                continue
            normal = _tangent_normal(discs[current], discs[j])
            if normal is None:
                continue
            turn = (math.atan2(normal[1], normal[0]) - turned) % (2.0 * math.pi)
            length = float(np.hypot(*(discs[j][0] - discs[current][0])))
            if turn < best_turn - 1e-12 or (abs(turn - best_turn) <= 1e-12 and length > best_length):
                best, best_turn, best_length = j, turn, length
        if best is None or turned + best_turn >= 2.0 * math.pi - 1e-12:
            break
        turned += best_turn
        order.append(best)
        current = best
    if len(order) > 1 and order[-1] == start:
        order.pop()  # the arc that runs through east into the first
    return order


def _hull_features(hull_discs: list[tuple[np.ndarray, float]]) -> np.ndarray:
    rows = np.zeros((len(hull_discs), 9))
    for k, (c, r) in enumerate(hull_discs):
        rows[k, 0:3] = c[0], c[1], r
        if len(hull_discs) > 1:
            cn, rn = hull_discs[(k + 1) % len(hull_discs)]
            normal = _tangent_normal((c, r), (cn, rn))
            rows[k, 3:5] = normal
            rows[k, 5:7] = c + r * normal
            rows[k, 7:9] = cn + rn * normal
    return rows


def _enclose_pair(a: tuple[np.ndarray, float], b: tuple[np.ndarray, float]) -> tuple[np.ndarray, float]:
    """The smallest circle holding discs a and b."""
    (ca, ra), (cb, rb) = a, b
    d = float(np.hypot(*(cb - ca)))
    if d + rb <= ra:
        return ca, ra
    if d + ra <= rb:
        return cb, rb
    radius = 0.5 * (d + ra + rb)
    return ca + (radius - ra) / d * (cb - ca), radius


def _enclose(discs: list[tuple[np.ndarray, float]]) -> tuple[np.ndarray, float]:
    """A circle holding every disc (grown disc by disc, largest first)."""
    ordered = sorted(discs, key=lambda d: -d[1])
    circle = ordered[0]
    for _ in range(2):  # a second pass picks up discs an early step left partly outside
        for disc in ordered:
            circle = _enclose_pair(circle, disc)
    return circle


def _wall_samples(rows: np.ndarray, spacing_m: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points along a hull's wall (rows of :meth:`Body.hull_features`), counter-clockwise, each with
    its unit tangent and the length of wall it stands for (midpoints of equal pieces of every arc
    and straight wall, at most ``spacing_m`` long)."""
    points, tangents, lengths = [], [], []
    count = rows.shape[0]
    for k in range(count):
        cx, cy, r = rows[k, 0], rows[k, 1], rows[k, 2]
        if count == 1:
            start, span = 0.0, 2.0 * math.pi
        else:
            start = math.atan2(rows[k - 1, 4], rows[k - 1, 3])
            span = (math.atan2(rows[k, 4], rows[k, 3]) - start) % (2.0 * math.pi)
        n = max(1, math.ceil(r * span / spacing_m))
        theta = start + (np.arange(n) + 0.5) * (span / n)
        points.append(np.column_stack((cx + r * np.cos(theta), cy + r * np.sin(theta))))
        tangents.append(np.column_stack((-np.sin(theta), np.cos(theta))))
        lengths.append(np.full(n, r * span / n))
        if count > 1:
            a, b = rows[k, 5:7], rows[k, 7:9]
            length = float(np.hypot(*(b - a)))
            m = max(1, math.ceil(length / spacing_m))
            points.append(a + ((np.arange(m) + 0.5) / m)[:, None] * (b - a))
            tangents.append(np.tile((b - a) / max(length, 1e-12), (m, 1)))
            lengths.append(np.full(m, length / m))
    return np.vstack(points), np.vstack(tangents), np.concatenate(lengths)


_TURNING_SHARE = 0.05  # of the field's speed: the least mean turning round a body that sets its sense


def incoming_turning(path: "Path", gamma_per_m: float, rows: np.ndarray) -> float:
    """How the attractive field (eq. 35's unit field, no obstacles) turns round a body: its mean
    component along the body's wall (rows of :meth:`Body.hull_features`), counter-clockwise,
    the circulation along the wall over the wall's length (the circulation being the integral
    of the field's vorticity over the body).  With the path's direction inside a circle, against
    it outside (the tangential flow fades with the distance from the path); about 0 far from the
    path, where the field crosses a body nearly straight."""
    points, tangents, lengths = _wall_samples(rows)
    attractive = VelocityField(path, (), gamma_per_m, options=FieldOptions.published())
    v = _field_grid(attractive.kernel_args(), np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1]), False)
    return float(np.sum((v * tangents).sum(axis=1) * lengths) / lengths.sum())


def field_bodies(obstacles: tuple[Obstacle, ...], options: FieldOptions, path: "Path",
                 gamma_per_m: float, windward_m: tuple[float, float] = (0.0, 0.0)) -> tuple[Body, ...]:
    """The bodies the field flies round (see :class:`Body`): each obstacle's field disc (radius +
    margin, and with a wind margin ``windward_m`` of length delta, grown by delta/2 more and moved
    delta/2 upwind: the module docstring); with ``merge_gap_m`` set, discs whose walls are closer
    than it (0: discs that touch or overlap) join one group, and groups whose hulls come that
    close join too, until none do, so that obstacles drawn overlapping, or a gap the margins
    close, are flown round as one.

    A body's sense (its vortex's) is its members' when they all give the same one; otherwise the
    way the attractive field itself turns round the body (:func:`incoming_turning`), so that the
    vortex turns the flow the same way.  Against it, the vortex and the incoming field meet head
    on along the wall where the latter runs tangent to it, and the upstream circulation (above 2)
    lifts that stagnation point off the wall into a weakly stable spiral: in 1,000 random layouts
    with the path's direction as every body's sense, 8 vehicles were held there for good, each
    beside a merged body 4-7 m outside its circle, round which the attractive field turns against
    the path's direction (a mean of 0.06-0.18 of its speed); with the sense reversed all 8
    completed their laps.  Where the field turns round the body by less than ``_TURNING_SHARE``
    of its speed (it crosses the body nearly straight, as on the approach to the path: the paper's
    scenes), and for an obstacle that follows another system (each report places it anew, and
    its sense must not change from one to the next), the sense is the path's direction.  A
    mission's own field then questions these senses along the ideal route from its start
    (:func:`plan_senses`)."""
    shift = 0.5 * np.asarray(windward_m, dtype=float)
    centres = [np.array(o.centre_enu_m, dtype=float) + shift for o in obstacles]
    radii = [o.radius_m + options.margin_m + float(np.hypot(*shift)) for o in obstacles]
    groups = [[i] for i in range(len(obstacles))]

    def features(group: list[int]) -> np.ndarray:
        discs = [(centres[i], radii[i]) for i in group]
        return _hull_features([discs[k] for k in _hull_order(discs)])

    def near(a: list[int], b: list[int], gap: float) -> bool:
        fb = features(b)
        for i in a:  # a member disc of a within the gap of b's hull
            if _hull_clearance(fb, 0, fb.shape[0], centres[i][0], centres[i][1])[2] - radii[i] < gap:
                return True
        fa = features(a)
        for row in fa:  # a wall of a's hull crossing b's hull
            for t in np.linspace(0.0, 1.0, 9):
                q = row[5:7] + t * (row[7:9] - row[5:7])
                if fa.shape[0] > 1 and _hull_clearance(fb, 0, fb.shape[0], q[0], q[1])[2] < gap:
                    return True
        return False

    if options.merge_gap_m is not None:
        merging = True
        while merging:
            merging = False
            for a in range(len(groups)):
                for b in range(a + 1, len(groups)):
                    if any(obstacles[i].moving for i in groups[a] + groups[b]):
                        continue  # a moving obstacle is its own body: the gap to it changes
                    if near(groups[a], groups[b], options.merge_gap_m) or near(groups[b], groups[a], options.merge_gap_m):
                        groups[a] = sorted(groups[a] + groups[b])
                        del groups[b]
                        merging = True
                        break
                if merging:
                    break
    bodies = []
    for members in groups:
        discs = [(centres[i], radii[i]) for i in members]
        order = _hull_order(discs)
        centre, radius = discs[order[0]] if len(order) == 1 else _enclose(discs)
        senses = {obstacles[i].sense for i in members}
        if len(senses) == 1 and 0 not in senses:
            sense = float(senses.pop())
        elif obstacles[members[0]].follow is not None:
            sense = float(path.direction)  # each report places it anew: its sense must not change
        else:
            turning = incoming_turning(path, gamma_per_m, _hull_features([discs[k] for k in order]))
            sense = float(np.sign(turning)) if abs(turning) >= _TURNING_SHARE else float(path.direction)
        bodies.append(
            Body(
                (float(centre[0]), float(centre[1])),
                float(radius),
                tuple(members),
                tuple(radii[i] for i in members),
                sense,
                tuple((float(centres[i][0]), float(centres[i][1])) for i in members),
                tuple(order),
                obstacles[members[0]].velocity_enu_m_s if len(members) == 1 else (0.0, 0.0),
                obstacles[members[0]].t0_s if len(members) == 1 else 0.0,
            )
        )
    return tuple(bodies)


@dataclass(frozen=True)
class FieldSample:
    """W (the desired velocity over Kv: V slowed by the braking, V itself without it) and its first
    three time derivatives along the motion, ENU, shape (4, 2): row k is the k-th derivative
    (1, 1/s, 1/s^2, 1/s^3)."""

    unit_derivs: np.ndarray

    @property
    def unit(self) -> np.ndarray:
        return self.unit_derivs[0]


# --- the composed field ---------------------------------------------------------------------------


@_jit
def _attractive(path_kind, path_params, direction, gamma, smooth, p):
    s, nrm = _path_kernel(path_kind, path_params, p)
    half = 0.5 * gamma
    f1 = jets.tanh(jets.scale(s, half))
    if smooth:
        f2 = jets.sub(jets.constant(1.0, s), jets.mul(f1, f1))
    else:
        f2 = jets.sub(jets.constant(1.0, s), jets.tanh(jets.scale(jets.absolute(s), half)))
    w = jets.add2(jets.scale2(jets.neg(f1), nrm), jets.scale2(jets.scale(f2, direction), jets.perp2(nrm)))
    return jets.normalize2(w)


_UPSTREAM_BAND = 0.5  # n.V over which the circulation falls from its upstream strength to the vortex's


@_jit
def _circulation(vortex, upstream, nv):
    """The vortex's strength at a point, a jet: ``upstream`` wherever the incoming field meets the
    wall or runs along it (n.V <= 0), ``vortex`` where it leaves it (n.V >= band), a C3 ramp in
    between (so that the field's three derivatives stay exact); ``upstream`` 0: ``vortex``
    everywhere.  On the wall the flow along it is ``2 t.V + strength * sense``: with the upstream
    strength above 2 it never stops where the flow comes in."""
    if upstream <= 0.0:
        return jets.constant(vortex, nv)
    x0 = 1.0 - nv[0] / _UPSTREAM_BAND
    if x0 <= 0.0:
        return jets.constant(vortex, nv)
    if x0 >= 1.0:
        return jets.constant(upstream, nv)
    x = jets.sub(jets.constant(1.0, nv), jets.scale(nv, 1.0 / _UPSTREAM_BAND))
    x2 = jets.mul(x, x)
    inner = jets.add(jets.constant(-84.0, nv), jets.mul(x, jets.sub(jets.constant(70.0, nv), jets.scale(x, 20.0))))
    poly = jets.add(jets.constant(35.0, nv), jets.mul(x, inner))
    return jets.add(jets.constant(vortex, nv), jets.scale(jets.mul(jets.mul(x2, x2), poly), upstream - vortex))


@_jit
def _evade(v, cx, cy, radius, sense, vortex, upstream, p):
    xi = jets.sub2(p, jets.constant2(cx, cy, p[0]))
    rho0 = math.sqrt(xi[0][0] ** 2 + xi[1][0] ** 2)
    if rho0 < _EPS_M:
        return v, jets.constant(1.0, p[0]), jets.constant(0.0, p[0])
    rho2 = jets.dot2(xi, xi)
    rho = jets.sqrt(rho2)
    xi_hat = jets.scale2(jets.recip(rho), xi)
    if rho0 >= radius:
        a = jets.scale(jets.recip(rho2), radius * radius)  # (r/rho)^2
        xv = jets.dot2(xi, v)
        vev = jets.sub2(jets.scale2(jets.add(a, jets.constant(1.0, a)), v),
                        jets.scale2(jets.scale(jets.div(jets.mul(a, xv), rho2), 2.0), xi))
        if vortex != 0.0 or upstream > 0.0:
            # (r/rho)^4: as strong as the doublet at the wall, gone within a few radii (a slower
            # (r/rho)^2 decay bent the field near obstacles beside the path twice as much)
            c = jets.scale(_circulation(vortex, upstream, jets.dot2(xi_hat, v)), sense)
            vev = jets.add2(vev, jets.scale2(jets.mul(jets.mul(a, a), c), jets.perp2(xi_hat)))
    else:
        a = jets.constant(1.0, p[0])
        nv = jets.dot2(xi_hat, v)
        vev = jets.add2(jets.times2(jets.sub2(v, jets.scale2(nv, xi_hat)), 2.0),
                        jets.scale2(jets.sub(jets.scale(jets.constant(1.0, p[0]), 4.0), jets.scale(rho, 4.0 / radius)), xi_hat))
        if vortex != 0.0 or upstream > 0.0:
            vev = jets.add2(vev, jets.scale2(jets.scale(_circulation(vortex, upstream, nv), sense), jets.perp2(xi_hat)))
    if math.sqrt(vev[0][0] ** 2 + vev[1][0] ** 2) < _EPS_M:
        return jets.constant2(-sense * xi_hat[1][0], sense * xi_hat[0][0], p[0]), jets.constant(0.0, p[0]), a
    return jets.normalize2(vev), jets.norm2(vev), a


@_jit
def _hull_clearance(features, first, count, x, y):
    """Which part of a hull wall is nearest (x, y): (0, k, d) disc k's arc or (1, k, d) the straight
    wall from disc k to the next, d the signed distance to the hull (negative inside).  Outside,
    the regions of the arcs (between the normals of the walls either side) and of the walls (feet
    within them) tile the plane, so the part is unique and the field continuous across them."""
    if count == 1:
        r = features[first]
        return 0, first, math.hypot(x - r[0], y - r[1]) - r[2]
    best_kind, best_k, best_d = 0, first, -1e300
    inside = True
    for j in range(count):
        k = first + j
        r = features[k]
        ex, ey = r[7] - r[5], r[8] - r[6]
        length2 = ex * ex + ey * ey
        d_line = (x - r[5]) * r[3] + (y - r[6]) * r[4]
        foot = ((x - r[5]) * ex + (y - r[6]) * ey) / length2 if length2 > 0.0 else 0.5
        if d_line > 0.0:
            inside = False
        if 0.0 <= foot <= 1.0 and (d_line > 0.0 or d_line > best_d):
            if d_line > 0.0:
                return 1, k, d_line
            best_kind, best_k, best_d = 1, k, d_line
    for j in range(count):
        k = first + j
        r = features[k]
        prev = features[first + (j - 1) % count]
        wx, wy = x - r[0], y - r[1]
        # within the arc: from the previous wall's normal to this one's, counter-clockwise
        a0 = math.atan2(prev[4], prev[3])
        span = (math.atan2(r[4], r[3]) - a0) % (2.0 * math.pi)
        at = (math.atan2(wy, wx) - a0) % (2.0 * math.pi)
        d = math.hypot(wx, wy) - r[2]
        if at <= span:
            if d >= 0.0:
                return 0, k, d
            if inside and d > best_d:
                best_kind, best_k, best_d = 0, k, d
    return best_kind, best_k, best_d


@_jit
def _hull_clearances(features, xs, ys):
    out = np.empty(xs.shape[0])
    for i in range(xs.shape[0]):
        out[i] = _hull_clearance(features, 0, features.shape[0], xs[i], ys[i])[2]
    return out


@_jit
def _evade_wall(v, row, r_next, sense, vortex, upstream, p):
    """Eqs. (42)-(45) written for a straight wall of the hull: with n its outward normal, d the
    distance to it and R the disc radius interpolated along it (continuous with the arcs at either
    end), the doublet's weight (r/rho)^2 becomes (R / (R + d))^2 and the field
    ``(1 - a)(n.V) n + (1 + a)(t.V) t`` (+ the vortex a^2 t), the circle's own formula in the
    wall's frame; inside, the circle's inside formula with rho/r = 1 + d/R."""
    nx, ny = row[3], row[4]
    ex, ey = row[7] - row[5], row[8] - row[6]
    length2 = ex * ex + ey * ey
    rel0 = jets.sub(p[0], jets.constant(row[5], p[0]))
    rel1 = jets.sub(p[1], jets.constant(row[6], p[0]))
    d = jets.add(jets.scale(rel0, nx), jets.scale(rel1, ny))
    foot = jets.scale(jets.add(jets.scale(rel0, ex), jets.scale(rel1, ey)), 1.0 / length2)
    radius = jets.add(jets.constant(row[2], p[0]), jets.scale(foot, r_next - row[2]))
    normal = jets.constant2(nx, ny, p[0])
    tangent = jets.perp2(normal)
    nv = jets.dot2(normal, v)
    tv = jets.dot2(tangent, v)
    one = jets.constant(1.0, p[0])
    if d[0] >= 0.0:
        q = jets.div(radius, jets.add(radius, d))
        a = jets.mul(q, q)
        vev = jets.add2(jets.scale2(jets.mul(jets.sub(one, a), nv), normal), jets.scale2(jets.mul(jets.add(one, a), tv), tangent))
        if vortex != 0.0 or upstream > 0.0:
            c = jets.scale(_circulation(vortex, upstream, nv), sense)
            vev = jets.add2(vev, jets.scale2(jets.mul(jets.mul(a, a), c), tangent))
    else:
        a = one
        vev = jets.sub2(jets.scale2(jets.scale(tv, 2.0), tangent), jets.scale2(jets.scale(jets.div(d, radius), 4.0), normal))
        if vortex != 0.0 or upstream > 0.0:
            vev = jets.add2(vev, jets.scale2(jets.scale(_circulation(vortex, upstream, nv), sense), tangent))
    if math.sqrt(vev[0][0] ** 2 + vev[1][0] ** 2) < _EPS_M:
        return jets.constant2(sense * tangent[0][0], sense * tangent[1][0], p[0]), jets.constant(0.0, p[0]), a
    return jets.normalize2(vev), jets.norm2(vev), a


@_jit
def _evade_body(v, body, hull, sense, vortex, upstream, p):
    """One body's bending of the field: the circle's formula on an arc (or a lone disc), the
    straight wall's between arcs."""
    first, count = int(body[1]), int(body[2])
    kind, k, _ = _hull_clearance(hull, first, count, p[0][0], p[1][0])
    row = hull[k]
    if kind == 0:
        return _evade(v, row[0], row[1], row[2], sense, vortex, upstream, p)
    nxt = hull[first + (k - first + 1) % count]
    return _evade_wall(v, row, nxt[2], sense, vortex, upstream, p)


MOVING_SHARE = 0.5  # of the field's speed: the fastest obstacle the field evades (module docstring)
_BRAKE_FLOOR = 0.1  # of Kv: the slowest the braking asks for, away from stagnation points
_PROBE_M = 0.5  # how far from the position the field's spatial rate of change is measured
_STAGNATION_FLOW = 0.3  # with the braking: the flow's magnitude below which the speed falls with it
_LOOK_M = 1.0  # how far ahead of the position along the field, and behind it, the braking looks for bends


@_jit
def _relative(p, body, time_s):
    """The position jet relative to a body's frame at its ``t0``: ``p - v (t - t0)``, the offset a
    jet in time (``v (t - t0)``, ``v``, 0, 0), so the hull rows (placed at t0) serve at any time."""
    if body[3] == 0.0 and body[4] == 0.0:
        return p
    dt = time_s - body[5]
    return jets.sub2(p, jets.vector(jets.line(body[3] * dt, body[3], p[0]), jets.line(body[4] * dt, body[4], p[0])))


@_jit
def _next_furthest(clearance, previous):
    """The body after ``previous`` (-1: the first) in the order the field applies them, furthest
    first: the larger clearance first, equal ones (and NaN, after every number) in index order."""
    best = -1
    for j in range(clearance.shape[0]):
        if (previous < 0 or _applied_before(clearance, previous, j)) and (best < 0 or _applied_before(clearance, j, best)):
            best = j
    return best


@_jit
def _applied_before(clearance, i, j):
    ci, cj = clearance[i], clearance[j]
    if ci == cj or (math.isnan(ci) and math.isnan(cj)):
        return i < j
    return math.isnan(cj) or ci > cj


@_jit
def _unit_and_slowing(fa, p):
    """:func:`_unit_slowing_drift` without the drift."""
    v, slowing, _ = _unit_slowing_drift(fa, p)
    return v, slowing


@_jit
def _unit_slowing_drift(fa, p):
    """The unit field at a position jet p (a vector jet, :mod:`.jets`): the attractive field bent by each body, furthest
    first (inside a body, its own push out of it: a merged body's members do not bend the field
    again, since their walls inside the hull would lead the vehicle into the hull's pockets); and,
    as a second jet, the slowing at stagnation points: the product over the bodies of
    ``|E| / sqrt(|E|^2 + (c a)^2)``, E a body's evasive flow before it is normalised, a its
    doublet weight (1 at and inside the wall, (r/rho)^2 outside) and c = ``_STAGNATION_FLOW``:
    1 far from the walls and wherever the flow is strong, falling to 0 at a stagnation point.
    There the unit field turns through 180 deg within a vanishing distance and its derivatives
    grow without bound; times the slowing it is the ideal fluid's own velocity ``E / sqrt(|E|^2 +
    (c a)^2)``, smooth through the stagnation point of the closest body (where they lie: on or
    beside its wall), so the feed-forward the law takes from the field stays bounded."""
    kind, params, direction, gamma, smooth, bodies, vortex, kv, hull, upstream, time_s = (
        fa[0], fa[1], fa[2], fa[3], fa[4], fa[5], fa[6], fa[7], fa[9], fa[10], fa[11])
    v = _attractive(kind, params, direction, gamma, smooth, p)
    slowing = jets.constant(1.0, p[0])
    drift = (0.0, 0.0)  # the closest body's velocity over Kv (0 for a fixed one)
    count = bodies.shape[0]
    if count == 0:
        return v, slowing, drift
    clearance = np.empty(count)
    for i in range(count):
        q = _relative(p, bodies[i], time_s)
        clearance[i] = _hull_clearance(hull, int(bodies[i, 1]), int(bodies[i, 2]), q[0][0], q[1][0])[2]
    i = -1
    for _ in range(count):
        i = _next_furthest(clearance, i)
        q = _relative(p, bodies[i], time_s)
        drift = (bodies[i, 3] / kv, bodies[i, 4] / kv)
        if drift[0] == 0.0 and drift[1] == 0.0:
            v, magnitude, a = _evade_body(v, bodies[i], hull, bodies[i, 0], vortex, upstream, q)
        else:
            # a moving body: the cylinder flow of the relative stream V - sigma (sigma = u / Kv,
            # |sigma| < 1/2), then the body's own velocity added back, V = sigma + lam e with lam > 0
            # the one that makes |V| = 1 (eq. 45 in the body's frame: e is tangent on the wall)
            sig = jets.constant2(drift[0], drift[1], p[0])
            e, magnitude, a = _evade_body(jets.normalize2(jets.sub2(v, sig)), bodies[i], hull, bodies[i, 0], vortex, upstream, q)
            se = jets.dot2(sig, e)
            lam = jets.sub(jets.sqrt(jets.add(jets.mul(se, se), jets.constant(1.0 - drift[0] ** 2 - drift[1] ** 2, se))), se)
            v = jets.add2(sig, jets.scale2(lam, e))
        m2 = jets.mul(magnitude, magnitude)
        if m2[0] <= 0.0:
            slowing = jets.constant(0.0, m2)
        else:
            ca = jets.scale(a, _STAGNATION_FLOW)
            slowing = jets.mul(slowing, jets.sqrt(jets.div(m2, jets.add(m2, jets.mul(ca, ca)))))
    return v, slowing, drift


@_jit
def _slowed(v, factor, drift):
    """``sigma + factor (V - sigma)``: a speed factor acting on the velocity relative to the closest
    body (sigma its velocity over Kv, 0 for a fixed one), so what is tangent to its wall in its
    frame stays tangent whatever the factor."""
    sig = jets.constant2(drift[0], drift[1], v[0])
    return jets.add2(sig, jets.scale2(factor, jets.sub2(v, sig)))


@_jit
def _unit(fa, p):
    """The unit field at a position jet p (:func:`_unit_and_slowing`)."""
    return _unit_and_slowing(fa, p)[0]


@_jit
def _largest(a, b, c):
    """A smooth maximum of three non-negative jets: their 4-norm ``(a^4 + b^4 + c^4)^(1/4)``.
    Within 19 % of the largest where two are equal and within 2 % where the next is half the
    largest; smooth wherever one is positive, so the field's time derivatives stay exact."""
    a2, b2, c2 = jets.mul(a, a), jets.mul(b, b), jets.mul(c, c)
    total = jets.add(jets.add(jets.mul(a2, a2), jets.mul(b2, b2)), jets.mul(c2, c2))
    return jets.sqrt(jets.sqrt(jets.shift(total, 1e-300)))


@_jit
def _change_at(fa, q, flow, a0):
    """``|dW|^2``: how much the obstacles' part of the flow at the probe position q differs from
    ``flow`` at the position itself, whose attractive field is ``a0`` (the attractive field's own
    change, harmless on the path, left out)."""
    kind, params, direction, gamma, smooth = fa[0], fa[1], fa[2], fa[3], fa[4]
    v, slowing, drift = _unit_slowing_drift(fa, q)
    dv = jets.sub2(jets.sub2(_slowed(v, slowing, drift), flow),
                   jets.sub2(_attractive(kind, params, direction, gamma, smooth, q), a0))
    return jets.dot2(dv, dv)


@_jit
def _demand_along(fa, p, flow, a0, distance_m):
    """The change of the obstacles' part of ``flow`` between p and ``p + distance_m * flow`` (ahead
    along the flow, or behind it for a negative distance), squared and in units of a change over
    ``_PROBE_M``: the demand :func:`_speed_factor` takes at the probes east and north, for where
    the vehicle is about to fly, or has just flown.  The probe goes along ``flow``, not the unit
    field: at a stagnation point the unit field turns through 180 deg within a vanishing distance,
    while the flow falls to zero smoothly and the probe comes back to p with it."""
    q = jets.add2(p, jets.times2(flow, distance_m))
    return jets.scale(_change_at(fa, q, flow, a0), (_PROBE_M / distance_m) ** 2)


@_jit
def _speed_factor(fa, p, flow):
    """The braking (a jet in (_BRAKE_FLOOR, 1]): the speed at which the obstacles' bending of the
    field is one the tracking law can follow.  A vehicle tracking ``Kv W(p)`` has the velocity error
    dynamics ``e' = -K e - Kv J e`` (J the field's spatial Jacobian): where Kv |J| approaches the
    law's velocity bandwidth the error no longer decays (beside a stagnation point J is a
    saddle).  The part of J due to the obstacles is measured by differences over ``_PROBE_M``
    east and north (their squares summed: J's Frobenius norm, whatever the axes) of ``flow``, the
    unit field times the slowing at stagnation points, ``D`` (the attractive field's own change,
    harmless on the path, left out).

    A difference over a probe's distance misses a bend that lies between the probes or just
    beyond them: at the inflection of an S-bend, or on the short straight wall of a hull between
    two arcs, ``D`` dips and the speed asked for rose by half and fell again within half a metre,
    faster than the vehicle can speed up and brake (random layouts: 3 m/s where the field asked
    0.4-0.9, then a wall).  So ``D`` is also taken, as the average rate over ``_LOOK_M`` (times the
    flow's strength), along the flow ahead of the position and behind it, and the largest of the three counts
    (:func:`_largest`, smooth): the speed falls before a bend and rises again only once the bend is
    ``_LOOK_M`` behind, where the tracking error it left has had time to decay.  Where the field
    bends evenly the axes' ``D`` is the largest (``|J u| <= |J|_F``) and little changes.

    With ``x = Kv D / (gain h)`` the speed is ``Kv f``, ``f = floor + (1 - floor) / sqrt(1 +
    x^2)``, so that ``Kv f |J|`` stays near ``gain`` (the braking's own gradient adds about as
    much).  A smooth function of the position wherever ``flow`` is (through stagnation points
    too): its time derivatives are exact like the field's."""
    kind, params, direction, gamma, smooth, kv, gain = fa[0], fa[1], fa[2], fa[3], fa[4], fa[7], fa[8]
    h = _PROBE_M
    a0 = _attractive(kind, params, direction, gamma, smooth, p)
    demand = jets.constant(0.0, p[0])
    for q in (jets.vector(jets.shift(p[0], h), p[1]), jets.vector(p[0], jets.shift(p[1], h))):  # east, north
        demand = jets.add(demand, _change_at(fa, q, flow, a0))
    demand = _largest(demand, _demand_along(fa, p, flow, a0, _LOOK_M), _demand_along(fa, p, flow, a0, -_LOOK_M))
    x2 = jets.scale(demand, (kv / (gain * h)) ** 2)
    one = jets.constant(1.0, p[0])
    return jets.add(jets.constant(_BRAKE_FLOOR, p[0]), jets.scale(jets.recip(jets.sqrt(jets.add(x2, one))), 1.0 - _BRAKE_FLOOR))


@_jit
def _compose(fa, p, scaled):
    """The composed field at a position jet p (a vector jet): the unit field, or with ``scaled`` the
    velocity as a fraction of Kv (the unit field times the braking factor and the slowing at
    stagnation points).  ``fa`` is
    :meth:`VelocityField.kernel_args`: path kind and parameters, direction, gamma, smooth blend,
    bodies (B, 3: sense, first hull row, hull rows), vortex, Kv, braking gain (0: none), hull rows
    (H, 9: :meth:`Body.hull_features`), upstream vortex (0: none)."""
    if scaled and fa[8] > 0.0:
        v, slowing, drift = _unit_slowing_drift(fa, p)
        flow = _slowed(v, slowing, drift)
        return _slowed(flow, _speed_factor(fa, p, flow), drift)
    return _unit(fa, p)


@_jit
def _field_unit(fa, p):
    """Unit field jet at a position jet p (vector jets, :mod:`.jets`)."""
    return _compose(fa, p, False)


@_jit
def _field_velocity(fa, p):
    """Desired velocity over Kv, a vector jet, at a position jet p: the unit field slowed by the
    braking near walls."""
    return _compose(fa, p, True)


@_jit
def _field_grid(fa, xs, ys, scaled):
    out = np.empty((xs.shape[0], 2))
    for i in range(xs.shape[0]):
        v = _compose(fa, _at(xs[i], ys[i]), scaled)
        out[i, 0] = v[0][0]
        out[i, 1] = v[1][0]
    return out


def _vector_jet(pos_jet: np.ndarray) -> tuple:
    """A vector jet (2, n) as the compiled kernels take it: a pair of n-tuples (:mod:`.jets`)."""
    p = np.asarray(pos_jet, dtype=float)
    return tuple(p[0].tolist()), tuple(p[1].tolist())


@dataclass(frozen=True)
class VelocityField:
    """The composed field of a path and obstacles.  ``gamma_per_m`` is eq. (36)'s gamma,
    ``speed_m_s`` the gain Kv of eq. (37)."""

    path: Path
    obstacles: tuple[Obstacle, ...] = ()
    gamma_per_m: float = 0.4
    speed_m_s: float = 2.0
    options: FieldOptions = field(default_factory=FieldOptions.default)
    # the wind margin a flight engages with (module docstring): a vector pointing upwind, ENU m;
    # every body grown by half its length and moved half of it upwind
    windward_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not all(math.isfinite(float(x)) for x in self.windward_m):
            raise ValueError(f"VelocityField.windward_m must be finite, got {self.windward_m}")
        bodies = field_bodies(self.obstacles, self.options, self.path, self.gamma_per_m, self.windward_m)
        for i, o in enumerate(self.obstacles):
            speed = math.hypot(*o.velocity_enu_m_s)
            if speed >= MOVING_SHARE * self.speed_m_s:
                raise ValueError(
                    f"obstacle {o.name or i} moves at {speed:g} m/s: at most {MOVING_SHARE:g} of the field's speed "
                    f"({MOVING_SHARE * self.speed_m_s:g} m/s of {self.speed_m_s:g}) can be evaded")
        body_rows, hull_rows = [], []
        for body in bodies:
            features = body.hull_features()
            body_rows.append((body.sense, len(hull_rows), len(features), *body.velocity_enu_m_s, body.t0_s))
            hull_rows.extend(features)
        object.__setattr__(self, "bodies", bodies)
        object.__setattr__(self, "_body_rows", np.array(body_rows, dtype=float).reshape(-1, 6))
        object.__setattr__(self, "_hull_rows", np.array(hull_rows, dtype=float).reshape(-1, 9))
        object.__setattr__(self, "_path_params", self.path.kernel_params())
        moving = [o.t0_s for o in self.obstacles if o.moving]
        object.__setattr__(self, "_t0_default", moving[0] if len(set(moving)) == 1 else 0.0)

    def kernel_args(self, time_s: float | None = None) -> tuple:
        """The arguments of the compiled field kernels for this field at ``time_s`` (the field's
        clock, s; None: every moving obstacle at its t0), for compiled callers."""
        return (
            int(self.path.kind),
            self._path_params,
            float(self.path.direction),
            float(self.gamma_per_m),
            bool(self.options.smooth_blend),
            self._body_rows,
            float(self.options.vortex),
            float(self.speed_m_s),
            float(self.options.brake_gain_per_s),
            self._hull_rows,
            float(self.options.upstream_vortex),
            float(self._t0_default if time_s is None else time_s),
        )

    def unit_jet(self, pos_jet: np.ndarray, time_s: float | None = None) -> np.ndarray:
        """Unit field as a jet (2, n) for a position jet (2, n) of Taylor coefficients (the kernels
        are compiled once for each n)."""
        return np.array(_field_unit(self.kernel_args(time_s), _vector_jet(pos_jet)))

    def velocity_jet(self, pos_jet: np.ndarray, time_s: float | None = None) -> np.ndarray:
        """W (the desired velocity over Kv) as a jet (2, n) for a position jet (2, n)."""
        return np.array(_field_velocity(self.kernel_args(time_s), _vector_jet(pos_jet)))

    def evaluate(self, pos_enu_m, vel_enu_m_s, acc_enu_m_s2, jerk_enu_m_s3, time_s: float | None = None) -> FieldSample:
        """W and its first three time derivatives (ENU, shape (4, 2)), W the desired velocity over
        Kv (V where there is no braking), at a horizontal position moving with the given velocity,
        acceleration and jerk (each a 2-vector, ENU)."""
        p = np.empty((2, 4))
        p[:, 0] = np.asarray(pos_enu_m, dtype=float)[:2]
        p[:, 1] = np.asarray(vel_enu_m_s, dtype=float)[:2]
        p[:, 2] = 0.5 * np.asarray(acc_enu_m_s2, dtype=float)[:2]
        p[:, 3] = np.asarray(jerk_enu_m_s3, dtype=float)[:2] / 6.0
        return FieldSample(jets.derivatives(self.velocity_jet(p, time_s)).T.copy())

    def unit_at(self, pos_enu_m, time_s: float | None = None) -> np.ndarray:
        """V at one position (2,)."""
        v = _field_unit(self.kernel_args(time_s), _at(float(pos_enu_m[0]), float(pos_enu_m[1])))
        return np.array((v[0][0], v[1][0]))

    def velocity_at(self, pos_enu_m, time_s: float | None = None) -> np.ndarray:
        """W = the desired velocity over Kv at one position (2,): V slowed by the braking."""
        v = _field_velocity(self.kernel_args(time_s), _at(float(pos_enu_m[0]), float(pos_enu_m[1])))
        return np.array((v[0][0], v[1][0]))

    def grid(self, xs_m: np.ndarray, ys_m: np.ndarray, time_s: float | None = None) -> np.ndarray:
        """V over the grid xs x ys: array (len(ys), len(xs), 2), for plots (Fig. 2 and 4)."""
        gx, gy = np.meshgrid(np.asarray(xs_m, dtype=float), np.asarray(ys_m, dtype=float))
        flat = _field_grid(self.kernel_args(time_s), gx.ravel().copy(), gy.ravel().copy(), False)
        return flat.reshape(gx.shape + (2,))

    def nearest_clearance_m(self, pos_enu_m, time_s: float | None = None) -> tuple[float, int]:
        """Clearance to the nearest obstacle's real wall (not the margin) and its index; (inf, -1)
        without obstacles."""
        if not self.obstacles:
            return float("inf"), -1
        c = [o.clearance_m(pos_enu_m, time_s) for o in self.obstacles]
        i = int(np.argmin(c))
        return float(c[i]), i


# --- the senses a route asks for ------------------------------------------------------------------

_CRAWL_SHARE = 0.3  # of Kv: below it the ideal route crawls
_ROUTE_STEP_M = 0.4  # the ideal route's step at the field's full speed (0.2 s at 2 m/s)
_ROUTE_TIME_FACTOR = 3.0  # the route's time limit over the time its length takes at the field's speed
_ROUTE_STEPS_MAX = 20_000  # a longer route (about 2.7 km) is not followed: the senses stay as chosen
_CRAWL_NEAR_M = 2.0  # a body is tried the other way when the crawling route comes this close to its wall
_FLIP_TRIALS_MAX = 4  # the most bodies tried, the closest to the crawling route first
CRAWL_FLIP_S = 10.0  # the least crawl that has the senses questioned, and the least a flip must save
_ROUTE_REACH_M = 0.5  # the route has reached the path within this of it
_STILL_SHARE = 0.05  # of Kv: below it the ideal route stands still
STILL_NUDGE_M = 0.05  # how far a nudged route standing still is moved off the nearest wall, a step


@_jit
def _nudge_off_wall(fa, x, y, distance_m):
    """(x, y) moved ``distance_m`` along the outward normal of the nearest body's hull wall."""
    bodies, hull = fa[5], fa[9]
    best, nx, ny = 1e300, 0.0, 0.0
    for i in range(bodies.shape[0]):
        first, count = int(bodies[i, 1]), int(bodies[i, 2])
        kind, k, d = _hull_clearance(hull, first, count, x, y)
        if d >= best:
            continue
        r = hull[k]
        if kind == 1:
            best, nx, ny = d, r[3], r[4]
        else:
            rho = math.hypot(x - r[0], y - r[1])
            if rho > _EPS_M:
                best, nx, ny = d, (x - r[0]) / rho, (y - r[1]) / rho
    return x + distance_m * nx, y + distance_m * ny


@_jit
def _route_crawl_s(fa, x, y, distance_m, lap_m, duration_s, dt_s, near, nudge_m):
    """The ideal route, ``p' = Kv W(p)`` from (x, y) (midpoint steps of ``dt_s``), until it has
    flown ``distance_m`` and ``lap_m`` past where it first comes within ``_ROUTE_REACH_M`` of the
    path, or for ``duration_s``: (the seconds it spends slower than ``_CRAWL_SHARE`` of Kv, where
    the braking holds it along a shear or the flow stops: there the route stays, and every second
    to ``duration_s`` counts; whether it flew both).  ``near[i]`` becomes the closest the route
    comes to body i's wall while it crawls (left as it was where it never crawls near).

    With ``nudge_m`` > 0, each step the route stands still (slower than ``_STILL_SHARE`` of Kv)
    moves it ``nudge_m`` off the nearest body's wall, as a vehicle's tracking error would: the
    route has none, so it can ride a wall's streamline into the saddle where the flow leaves the
    wall and stand there for the rest of its time, where a vehicle leaves at once.  Nudged, the
    route leaves a saddle; a sink or a cycle holds it as before."""
    kv = fa[7]
    bodies, hull = fa[5], fa[9]
    crawl = 0.0
    flown = 0.0
    lapped = -1.0  # flown since the route first came within _ROUTE_REACH_M of the path
    t = 0.0
    while t < duration_s and (flown < distance_m or lapped < lap_m):
        if lapped < 0.0 and abs(_path_kernel(fa[0], fa[1], _at(x, y))[0][0]) < _ROUTE_REACH_M:
            lapped = 0.0
        v = _compose(fa, _at(x, y), True)
        w = _compose(fa, _at(x + 0.5 * dt_s * kv * v[0][0], y + 0.5 * dt_s * kv * v[1][0]), True)
        speed = math.hypot(w[0][0], w[1][0])
        if speed < _CRAWL_SHARE:
            crawl += dt_s
            for i in range(bodies.shape[0]):
                d = _hull_clearance(hull, int(bodies[i, 1]), int(bodies[i, 2]), x, y)[2]
                if d < near[i]:
                    near[i] = d
            if nudge_m > 0.0 and speed < _STILL_SHARE and bodies.shape[0] > 0:
                x, y = _nudge_off_wall(fa, x, y, nudge_m)
        x += dt_s * kv * w[0][0]
        y += dt_s * kv * w[1][0]
        flown += dt_s * kv * speed
        if lapped >= 0.0:
            lapped += dt_s * kv * speed
        t += dt_s
    return crawl, flown >= distance_m and lapped >= lap_m


def route_lap_m(field: "VelocityField") -> float:
    """How far past where it first reaches the path the ideal route is followed: one lap (or 100 m
    along an open path), a quarter longer for the detours round the bodies."""
    return 1.25 * (field.path.length_m() if getattr(field.path, "closed", False) else 100.0)


def route_length_m(field: "VelocityField", start_enu_m) -> float:
    """The least the ideal route is followed to judge the senses: the approach to the path and
    :func:`route_lap_m`, the approach too a quarter longer."""
    approach = abs(float(field.path.signed_distances_m(np.asarray(start_enu_m, dtype=float)[:2])[0]))
    return 1.25 * approach + route_lap_m(field)


def route_time_limit_s(field: "VelocityField", start_enu_m) -> float:
    """How long the ideal route is followed at most: ``_ROUTE_TIME_FACTOR`` times the time
    :func:`route_length_m` takes at the field's speed."""
    return _ROUTE_TIME_FACTOR * route_length_m(field, start_enu_m) / field.speed_m_s


def _follow_route(field: "VelocityField", start_enu_m, body_senses: np.ndarray | None,
                  near_m: np.ndarray | None, nudge_m: float) -> tuple[float, bool]:
    """:func:`_route_crawl_s` from a start over :func:`route_length_m` and :func:`route_lap_m`
    within :func:`route_time_limit_s`, in steps of ``_ROUTE_STEP_M`` at the field's speed, with the
    bodies' senses ``body_senses`` (default: theirs): (its crawl, s; whether it flew them)."""
    args = list(field.kernel_args())
    if body_senses is not None:
        rows = args[5].copy()
        rows[:, 0] = body_senses
        args[5] = rows
    near = np.full(len(field.bodies), np.inf) if near_m is None else near_m
    x, y = (float(c) for c in np.asarray(start_enu_m, dtype=float)[:2])
    crawl, flown = _route_crawl_s(tuple(args), x, y, route_length_m(field, start_enu_m), route_lap_m(field),
                                  route_time_limit_s(field, start_enu_m), _ROUTE_STEP_M / field.speed_m_s, near,
                                  float(nudge_m))
    return float(crawl), bool(flown)


def route_crawl_s(field: "VelocityField", start_enu_m, body_senses: np.ndarray | None = None,
                  near_m: np.ndarray | None = None) -> float:
    """How long the ideal route from a start crawls (:func:`_follow_route`), with the bodies'
    senses ``body_senses`` (default: theirs).  ``near_m`` (one per body, given as +inf) receives
    the closest the route comes to each body's wall while it crawls."""
    return _follow_route(field, start_enu_m, body_senses, near_m, 0.0)[0]


def nudged_route_cost_s(field: "VelocityField", start_enu_m, body_senses: np.ndarray | None = None) -> float:
    """The crawl of the route nudged off saddles (``nudge_m`` ``STILL_NUDGE_M``), plus
    :func:`route_time_limit_s` where it has not flown its approach and lap by then (it is held in
    a sink, or circles): what a flip costs is weighed on it."""
    crawl, flown = _follow_route(field, start_enu_m, body_senses, None, STILL_NUDGE_M)
    return crawl if flown else crawl + route_time_limit_s(field, start_enu_m)


def plan_senses(field: "VelocityField", start_enu_m) -> "VelocityField":
    """The field with each body's sense the one its ideal route from ``start_enu_m`` asks for.

    A body's sense (:func:`field_bodies`) is chosen from the attractive field alone; where the
    route from the start meets the body matters too.  In random layouts, vehicles were led round
    the far side of large merged bodies that reach across the path or lie beside the approach,
    30-50 m at the braking's floor, or held on a hull's straight wall, and did not fly their lap
    by the time cap (8 of 2,000 layouts).  So where the ideal route (:func:`route_crawl_s`)
    crawls for ``CRAWL_FLIP_S`` or more, the bodies whose sense no obstacle fixes and whose wall
    the crawling route comes within ``_CRAWL_NEAR_M`` of are tried the other way, the closest
    first and at most ``_FLIP_TRIALS_MAX`` of them, and a flip is kept where it saves at least
    ``CRAWL_FLIP_S`` of crawl and costs the route nudged off saddles
    (:func:`nudged_route_cost_s`) less than it saves.  Without that check, a body reaching
    across the path was flipped because the route round it the short way stood at the saddle
    where the flow leaves its wall (87.6 s of crawl against 76.4); the other way round the flow
    circulates between the wall and the path, and the vehicle was held there until the time
    cap.  Nudged, the short way crawled 40.2 s and the other did not fly its lap.  The nudge
    also frees the route from holds that hold a vehicle, so it judges no flip alone: refused
    wherever the nudged route crawled any longer, a flip that saved 19 s and cost the nudged
    route 17 s was refused, and that vehicle collided.  The route is followed a lap past where it
    first reaches the path: counted from the start alone, routes that went the long way round a
    body ran out of length before the sink beyond it that held their vehicles (2 of 2,000
    layouts).  Whether a route flies its lap is judged on the nudged route, since the route
    alone can stand at a saddle to its time limit where a vehicle goes on.  The nudged route is
    followed only for a flip that saves crawl (and once for the senses before it).  The flipped
    bodies' members get that sense as their own, so a field rebuilt from its obstacles has the
    same senses.  Only for a field with a vortex and the braking, fixed obstacles (a moving
    obstacle's route is not known ahead) and a route of at most ``_ROUTE_STEPS_MAX`` steps (its
    approach and lap within about 2.1 km); the published field is left as published.  It runs
    where a mission is loaded, never in flight
    (:meth:`companion.mission.model.Mission.changed_in_flight`)."""
    if field.options.brake_gain_per_s <= 0.0 or not field.options.circulates:
        return field
    if not field.bodies or any(o.moving or o.follow is not None for o in field.obstacles):
        return field
    if route_time_limit_s(field, start_enu_m) * field.speed_m_s / _ROUTE_STEP_M > _ROUTE_STEPS_MAX:
        return field
    senses = np.array([b.sense for b in field.bodies], dtype=float)
    near = np.full(len(field.bodies), np.inf)
    best = route_crawl_s(field, start_enu_m, senses, near)
    if best < CRAWL_FLIP_S:
        return field
    free = [i for i, b in enumerate(field.bodies)
            if near[i] <= _CRAWL_NEAR_M and all(field.obstacles[m].sense == 0 for m in b.members)]
    flipped = []
    best_nudged = None  # followed only for a flip that saves crawl
    for i in sorted(free, key=lambda i: near[i])[:_FLIP_TRIALS_MAX]:
        trial = senses.copy()
        trial[i] = -trial[i]
        crawl = route_crawl_s(field, start_enu_m, trial)
        if crawl > best - CRAWL_FLIP_S:
            continue
        if best_nudged is None:
            best_nudged = nudged_route_cost_s(field, start_enu_m, senses)
        nudged = nudged_route_cost_s(field, start_enu_m, trial)
        if nudged - best_nudged < best - crawl:
            senses, best, best_nudged = trial, crawl, nudged
            flipped.append(i)
    if not flipped:
        return field
    obstacles = list(field.obstacles)
    for i in flipped:
        for m in field.bodies[i].members:
            obstacles[m] = dataclasses.replace(obstacles[m], sense=int(senses[i]))
    return dataclasses.replace(field, obstacles=tuple(obstacles))
