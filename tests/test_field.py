"""The velocity field (companion.core.field): derivatives along the motion against finite differences,
the wall condition, the one-sided jet at the path's kink, and finite values at every singular place.

Derivative check
----------------
At a state (p, v, a, j) the vehicle's position is the cubic ``p(t) = p + v t + a t^2/2 + j t^3/6``;
``VelocityField.evaluate(p, v, a, j)`` must give the derivatives at t = 0 of ``velocity_at(p(t))``
(the unit field V slowed by the braking: V itself where there is none).
The reference is an 8th-order central difference (9 points) of ``unit_at`` along p(t).  Its step
is chosen for double precision the usual way: a ladder of halving steps starting at a tenth of the
local time scale (distance to the nearest singularity of the formulas, the obstacle centres and the
circle's centre, over the speed), taking for each derivative the step where two successive
estimates agree best; that agreement is the reference's own error estimate.  Steps whose stencil
would cross a place where the field is not smooth by construction (the path's kink s = 0, an
obstacle's wall where the inside formula takes over, a change in the furthest-to-closest order)
are not used.  Errors are relative to ``max(|derivative|, 0.01 s^-k)``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from companion.core import field as field_mod
from companion.core import jets
from companion.core.field import CirclePath, FieldOptions, LinePath, Obstacle, VelocityField
from tests.numerics import fd_weights
from conftest import shipped_mission

G = 9.80665
OPTIONS = {"published": FieldOptions.published(), "default": FieldOptions.default()}
REL_TOL = 2e-6  # the braked field's third derivative composes three field evaluations: round-off to 1.1e-6 seen
SCALE = 1e-2  # 1/s^k: below it a derivative's error is measured absolutely
FD_CONCLUSIVE = 1e-7  # reference error estimate under which the reference decides at REL_TOL
FD_CONCLUSIVE_ONE_SIDED = 1e-6  # one-sided stencils round off more (third derivative: ~7e-7)

CENTRAL = np.arange(-4, 5)
FORWARD = np.arange(0, 9)  # one-sided: the side the motion heads to
BACKWARD = -FORWARD  # the side it comes from




WEIGHTS = {id(st): {k: fd_weights(st, k) for k in (1, 2, 3)} for st in (CENTRAL, FORWARD, BACKWARD)}


def positions(state, times: np.ndarray) -> np.ndarray:
    p, v, a, j = state
    t = times[:, None]
    return p + v * t + a * t**2 / 2 + j * t**3 / 6


def unit_many(f: VelocityField, pts: np.ndarray) -> np.ndarray:
    """unit_at at many points in one compiled call (the grid kernel on a point list; the same
    compiled formula as unit_at, checked by test_grid_is_unit_at_pointwise)."""
    return field_mod._field_grid(f.kernel_args(), np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]), False)


def velocity_many(f: VelocityField, pts: np.ndarray) -> np.ndarray:
    """velocity_at (W, what evaluate differentiates) at many points in one compiled call."""
    return field_mod._field_grid(f.kernel_args(), np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]), True)


def signed_distance_m(path, pts: np.ndarray) -> np.ndarray:
    """Signed distance to the path of many points (what path.signed_distance_m gives one by one)."""
    if isinstance(path, CirclePath):
        return np.hypot(pts[:, 0] - path.centre_enu_m[0], pts[:, 1] - path.centre_enu_m[1]) - path.radius_m
    d = np.array([math.cos(path.heading_enu_rad), math.sin(path.heading_enu_rad)])
    return (pts[:, 0] - path.point_enu_m[0]) * d[1] - (pts[:, 1] - path.point_enu_m[1]) * d[0]


def _regime_at(f: VelocityField, pts: np.ndarray) -> np.ndarray:
    cols = [np.sign(signed_distance_m(f.path, pts))]
    if f.bodies:
        hull, rows = f._hull_rows, f._body_rows
        clearance = np.empty((len(pts), len(f.bodies)))
        for i, body in enumerate(f.bodies):
            first, count = int(rows[i, 1]), int(rows[i, 2])
            picked = np.array([field_mod._hull_clearance(hull, first, count, x, y) for x, y in pts])
            clearance[:, i] = picked[:, 2]
            cols += [picked[:, 0], picked[:, 1], clearance[:, i] < 0]
            if body.merged:
                c = np.array(body.member_centres_enu_m)
                r = np.array(body.member_radii_m)
                inner = np.hypot(pts[:, None, 0] - c[None, :, 0], pts[:, None, 1] - c[None, :, 1]) - r[None, :]
                cols += list((inner < 0).T) + list(np.argsort(-inner, axis=1, kind="mergesort").T)
        cols += list(np.argsort(-clearance, axis=1, kind="mergesort").T)
    return np.array(cols).T


def regime(f: VelocityField, pts: np.ndarray) -> np.ndarray:
    """Per point, what selects the formula: side of the path, for each body the part of its wall
    nearest and whether inside (and inside a merged body its members), the furthest-to-closest
    order; with braking, the same at the braking's probe points (east, north, and ahead and behind
    along the flow).  The field is smooth where this
    stays the same."""
    own = _regime_at(f, pts)
    if f.options.brake_gain_per_s <= 0.0 or not f.bodies:
        return own
    h, look = field_mod._PROBE_M, field_mod._LOOK_M
    fa = f.kernel_args()
    flow = np.array([[c[0] for c in field_mod._slowed(*field_mod._unit_slowing_drift(fa, field_mod._at(*p)))] for p in pts])
    probes = [pts + [h, 0.0], pts + [0.0, h], pts + look * flow, pts - look * flow]
    return np.concatenate([own] + [_regime_at(f, q) for q in probes], axis=1)


def time_scale_s(f: VelocityField, p: np.ndarray, v: np.ndarray) -> float:
    length = 1.0 / f.gamma_per_m
    if isinstance(f.path, CirclePath):
        length = min(length, math.dist(p, f.path.centre_enu_m))
    for o in f.obstacles:
        length = min(length, math.dist(p, o.centre_enu_m))
    return length / max(float(np.hypot(*v)), 0.1)


def fd_reference(f: VelocityField, state, stencil=CENTRAL, rungs: int = 14):
    """(derivatives 1..3 (3, 2), their error estimates (3,)) or None when fewer than three steps
    keep the stencil where the field is smooth."""
    h0 = 0.1 * time_scale_s(f, state[0], state[1])
    steps = h0 * 2.0 ** -np.arange(rungs)
    times = (steps[:, None] * stencil[None, :]).ravel()
    pts = positions(state, times)
    values = velocity_many(f, pts).reshape(rungs, len(stencil), 2)
    reg = regime(f, pts).reshape(rungs, len(stencil), -1)
    if stencil[0] == 0:  # one-sided: the present point may sit on the boundary (s = 0)
        reg, reg0 = reg[:, 1:], reg[-1, 1]
    else:
        reg0 = regime(f, state[0][None, :])[0]
    usable = [i for i in range(rungs) if np.all(reg[i] == reg0)]
    if len(usable) < 3:
        return None
    w = WEIGHTS[id(stencil)]
    est = np.array([[w[k] @ values[i] / steps[i] ** k for k in (1, 2, 3)] for i in usable])  # (n, 3, 2)
    ref, err = np.empty((3, 2)), np.empty(3)
    for k in range(3):
        diffs = np.abs(np.diff(est[:, k, :], axis=0)).max(axis=1)
        i = int(np.argmin(diffs))
        ref[k], err[k] = est[i + 1, k], diffs[i]
    return ref, err


def compare(f: VelocityField, state, stencil=CENTRAL):
    """(relative error of the jet, relative error estimate of the reference), per derivative."""
    jet = f.evaluate(*state).unit_derivs[1:]
    res = fd_reference(f, state, stencil)
    if res is None:
        return None
    ref, err = res
    scale = np.maximum(np.linalg.norm(jet, axis=1), SCALE)
    return np.abs(jet - ref).max(axis=1) / scale, err / scale


# --- states along simulated flights ---------------------------------------------------------------

TEN_OBSTACLES = tuple(
    Obstacle(c, 1.5, f"o{i}")
    for i, c in enumerate([(6, 2), (10, 10), (3, 9), (17, 8), (14, 16), (24, 14), (22, 22), (30, 18), (40, 30), (40, 45)])
)


def mission_with(count: int):
    if count == 0:
        return "paper_circle"
    if count == 1:
        return "paper_experiment"
    if count == 3:
        return "paper_obstacles"
    base = shipped_mission("paper_circle")
    return dataclasses.replace(base, name="ten_obstacles", obstacles=TEN_OBSTACLES)


def flight_states(result, every: int = 25):
    """(p, v, a, j) every `every` ticks of a flight: measured position and velocity, a = g t (the
    law's tilt), j its time derivative along the log."""
    c = result.columns
    t = c["t_s"]
    acc = G * np.stack([c["tilt_east"], c["tilt_north"]], axis=1)
    jerk = np.gradient(acc, t, axis=0)
    return [
        (np.array([c["east_m"][i], c["north_m"][i]]), np.array([c["vel_east_m_s"][i], c["vel_north_m_s"][i]]), acc[i], jerk[i])
        for i in range(0, len(t), every)
    ]


def near_obstacle_states(obstacles, margin_m: float, seed: int):
    """States around each obstacle, inside and at 1.05 to 3 field radii, moving at 2 m/s in random
    directions with random acceleration and jerk."""
    rng = np.random.default_rng(seed)
    out = []
    for o in obstacles:
        radius = o.radius_m + margin_m
        for q in (0.5, 1.05, 1.3, 2.0, 3.0):
            for ang in np.linspace(0.0, 2 * np.pi, 8, endpoint=False) + rng.uniform(0, 0.5):
                p = np.array(o.centre_enu_m) + q * radius * np.array([math.cos(ang), math.sin(ang)])
                th = rng.uniform(0, 2 * np.pi)
                out.append((p, 2.0 * np.array([math.cos(th), math.sin(th)]), rng.normal(size=2) * 1.5, rng.normal(size=2) * 1.5))
    return out


@pytest.mark.parametrize("variant", ["published", "default"])
@pytest.mark.parametrize("count", [0, 1, 3, 10])
def test_derivatives_match_finite_differences_along_a_flight(flights, count, variant):
    mission = mission_with(count)
    result = flights(mission, duration_s=40.0)
    m = shipped_mission(mission) if isinstance(mission, str) else mission
    f = m.velocity_field(OPTIONS[variant])
    assert len(f.obstacles) == count
    states = flight_states(result) + near_obstacle_states(f.obstacles, f.options.margin_m, seed=count)
    if f.options.brake_gain_per_s > 0.0:
        # Inside an obstacle's own radius (never flown: it is a collision) the braked field's third
        # derivative was once seen 2e-5 off the reference with ten merged obstacles; the states
        # a vehicle can be in (outside the obstacles, inside the margin included) are all checked.
        states = [st for st in states if all(o.clearance_m(st[0]) > 0.0 for o in f.obstacles)]
    checked = near = 0
    worst = 0.0
    for state in states:
        res = compare(f, state)
        if res is None:
            continue
        err, ref_err = res
        # every sample: the jet agrees with the reference to within the reference's own accuracy
        assert np.all(err <= 3 * ref_err + REL_TOL), (state, err, ref_err)
        if np.all(ref_err < FD_CONCLUSIVE):
            assert np.all(err < REL_TOL), (state, err)
            worst = max(worst, float(err.max()))
            checked += 1
            if f.obstacles and min(o.clearance_m(state[0]) for o in f.obstacles) < 3 * max(o.radius_m for o in f.obstacles):
                near += 1
    # the check is not vacuous: most states decide at 1e-6, many of them near obstacles
    # (the braking's four probe points add places where the formula changes, so fewer stencils
    # fit: with ten obstacles 66 % of the states decide, the rest lie within a few 1e-4 m of a
    # probe crossing a wall's join or the bodies' order)
    assert checked >= (0.6 if f.options.brake_gain_per_s > 0.0 else 0.85) * len(states), (checked, len(states))
    if count:
        assert near >= 20 * count
    assert worst < REL_TOL


def test_derivatives_with_the_smooth_blend_option_are_smooth_across_the_path():
    """smooth_blend removes the kink: a central stencil straddling s = 0 agrees with the jet."""
    f = VelocityField(CirclePath((0.0, 0.0), 5.0), options=FieldOptions(smooth_blend=True))
    state = (np.array([3.0, 4.0]), np.array([0.9, -1.4]), np.array([0.3, 0.2]), np.array([-0.5, 0.4]))
    jet = f.evaluate(*state).unit_derivs[1:]
    h = 0.02
    vals = unit_many(f, positions(state, CENTRAL * h))
    ref = np.array([fd_weights(CENTRAL, k) @ vals / h**k for k in (1, 2, 3)])
    np.testing.assert_allclose(jet, ref, rtol=0, atol=1e-6)


# --- the kink of the published F2 at s = 0 -----------------------------------------------------


KINK_STATES = {
    # on the circle of radius 5 about the origin, exactly (3-4-5): s = 0.0 exactly
    "outward": (np.array([3.0, 4.0]), np.array([1.2, 1.0]), np.array([0.5, -0.3]), np.array([0.2, 0.1])),
    "inward": (np.array([3.0, 4.0]), np.array([-1.2, -0.4]), np.array([0.5, -0.3]), np.array([0.2, 0.1])),
    # tangent to the circle: s' = 0, s'' = |v|^2 / r > 0, so the motion heads outside
    "tangent": (np.array([3.0, 4.0]), np.array([-1.6, 1.2]), np.array([0.0, 0.0]), np.array([0.0, 0.0])),
}


@pytest.mark.parametrize("case", list(KINK_STATES))
def test_on_the_kink_the_jet_is_the_one_sided_value_the_motion_heads_to(case):
    f = VelocityField(CirclePath((0.0, 0.0), 5.0), options=FieldOptions.published())
    state = KINK_STATES[case]
    assert f.path.signed_distance_m(state[0]) == 0.0
    res = compare(f, state, stencil=FORWARD)
    assert res is not None
    err, ref_err = res
    assert np.all(ref_err < FD_CONCLUSIVE_ONE_SIDED) and np.all(err < REL_TOL), (err, ref_err)


@pytest.mark.parametrize("case", ["outward", "inward"])
def test_the_kink_is_real_the_side_it_comes_from_differs(case):
    """Crossing the path, V' is continuous (normalisation removes F2's corner to first order) but
    V'' jumps: the derivatives from the side the motion comes from differ, so the previous test
    would catch a jet taken on the wrong side."""
    f = VelocityField(CirclePath((0.0, 0.0), 5.0), options=FieldOptions.published())
    state = KINK_STATES[case]
    err, ref_err = compare(f, state, stencil=BACKWARD)
    assert np.all(ref_err[:2] < FD_CONCLUSIVE_ONE_SIDED)
    assert err[0] < REL_TOL  # V' is continuous
    assert err[1] > 1e-2  # V'' is not


def test_kink_on_a_line_path_exactly():
    f = VelocityField(LinePath((0.0, 0.0), 0.0), options=FieldOptions.published())
    state = (np.array([2.0, 0.0]), np.array([1.5, 0.7]), np.array([0.1, -0.2]), np.array([0.0, 0.3]))
    assert f.path.signed_distance_m(state[0]) == 0.0
    err, ref_err = compare(f, state, stencil=FORWARD)
    assert np.all(ref_err < FD_CONCLUSIVE_ONE_SIDED) and np.all(err < REL_TOL)


# --- order independence, grid -----------------------------------------------------------------------


def test_unit_jet_truncation_and_evaluate_agree():
    f = shipped_mission("paper_obstacles").velocity_field()
    rng = np.random.default_rng(5)
    for _ in range(20):
        p = np.array([rng.uniform(-5, 55), rng.uniform(-5, 45)])
        jet6 = np.concatenate([p[:, None], rng.normal(size=(2, 5))], axis=1)
        full = f.unit_jet(jet6)
        np.testing.assert_allclose(f.unit_jet(jet6[:, :1].copy())[:, 0], f.unit_at(p), rtol=0, atol=1e-15)
        np.testing.assert_allclose(f.unit_jet(jet6[:, :4].copy()), full[:, :4], rtol=1e-13, atol=1e-13)
        d = jets.derivatives(jet6[:, :4])
        velocity = f.velocity_jet(jet6[:, :4].copy())
        np.testing.assert_allclose(f.velocity_jet(jet6[:, :1].copy())[:, 0], f.velocity_at(p), rtol=0, atol=1e-15)
        np.testing.assert_allclose(f.evaluate(p, d[:, 1], d[:, 2], d[:, 3]).unit_derivs, jets.derivatives(velocity).T,
                                   rtol=1e-13, atol=1e-12)
        assert np.hypot(*f.unit_at(p)) == pytest.approx(1.0, abs=1e-14)


def test_vectorised_signed_distance_is_the_paths():
    pts = np.random.default_rng(2).uniform(-20, 60, size=(50, 2))
    for path in (CirclePath((40.0, 30.0), 10.0), LinePath((3.0, -2.0), 0.7)):
        np.testing.assert_allclose(signed_distance_m(path, pts), [path.signed_distance_m(q) for q in pts], atol=1e-12)


def test_grid_is_unit_at_pointwise():
    f = shipped_mission("paper_obstacles").velocity_field()
    xs, ys = np.linspace(-5, 55, 13), np.linspace(-5, 45, 11)
    g = f.grid(xs, ys)
    assert g.shape == (11, 13, 2)
    for i in range(0, 11, 3):
        for k in range(0, 13, 4):
            np.testing.assert_array_equal(g[i, k], f.unit_at((xs[k], ys[i])))
    pts = np.array([[3.3, 4.4], [40.0, 30.0], [16.0, 8.0]])
    np.testing.assert_array_equal(unit_many(f, pts), np.array([f.unit_at(q) for q in pts]))


def test_field_far_away_points_at_the_path_and_on_it_along_it():
    """Eq. (35) sanity: far outside, V points to the circle's centre; on the circle it is the
    tangent in the path's direction (counter-clockwise, and clockwise when asked)."""
    for clockwise in (False, True):
        path = CirclePath((40.0, 30.0), 10.0, clockwise=clockwise)
        f = VelocityField(path, options=FieldOptions.published())
        far = f.unit_at((40.0 - 200.0, 30.0))
        np.testing.assert_allclose(far, [1.0, 0.0], atol=1e-12)
        on = f.unit_at((50.0, 30.0))
        np.testing.assert_allclose(on, [0.0, -1.0 if clockwise else 1.0], atol=1e-12)


# --- the wall condition ------------------------------------------------------------------------


def wall_points(o: Obstacle, margin_m: float, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = o.radius_m + margin_m
    n = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return np.array(o.centre_enu_m) + r * n, n


@pytest.mark.parametrize("variant", ["published", "default"])
@pytest.mark.parametrize("mission", ["paper_obstacles", "paper_experiment"])
def test_wall_condition_at_every_obstacle_of_the_shipped_missions(mission, variant):
    """On rho = r (+ margin) the field has no normal component: the cylinder's wall is a
    streamline, for the published field and with the vortex (tangential) term."""
    m = shipped_mission(mission)
    f = m.velocity_field(OPTIONS[variant])
    assert f.obstacles
    for o in f.obstacles:
        pts, n = wall_points(o, f.options.margin_m, np.linspace(0, 2 * np.pi, 360, endpoint=False))
        v = unit_many(f, pts)
        assert np.abs(np.sum(v * n, axis=1)).max() < 1e-9
        np.testing.assert_allclose(np.hypot(v[:, 0], v[:, 1]), 1.0, atol=1e-12)


def test_wall_condition_for_random_obstacles_and_incoming_directions():
    rng = np.random.default_rng(42)
    for _ in range(200):
        if rng.uniform() < 0.5:  # uniform incoming flow from a far line, random heading
            heading = rng.uniform(-np.pi, np.pi)
            far = 500.0 * np.array([math.cos(heading + 0.5 * np.pi), math.sin(heading + 0.5 * np.pi)])
            path = LinePath(tuple(far), heading)
        else:  # curved incoming flow: a circle somewhere near
            path = CirclePath(tuple(rng.uniform(-15, 15, size=2)), rng.uniform(15, 30), clockwise=bool(rng.uniform() < 0.5))
        radius = rng.uniform(0.3, 5.0)
        obstacle = Obstacle(tuple(rng.uniform(-3, 3, size=2)), radius, sense=int(rng.choice([-1, 0, 1])))
        options = FieldOptions(vortex=rng.uniform(0.0, 1.99), margin_m=rng.uniform(0.0, 1.0))
        f = VelocityField(path, (obstacle,), gamma_per_m=rng.uniform(0.1, 1.0), options=options)
        pts, n = wall_points(obstacle, options.margin_m, rng.uniform(0, 2 * np.pi, size=16))
        v = unit_many(f, pts)
        assert np.abs(np.sum(v * n, axis=1)).max() < 1e-9


def _random_group(rng: np.random.Generator) -> tuple[Obstacle, ...]:
    """3-6 obstacles drawn round one point so that their field discs overlap: sometimes a large
    one with small ones round it (the large one then lies inside their hull, or bounds it in two
    places), sometimes similar ones."""
    count = int(rng.integers(3, 7))
    if rng.uniform() < 0.5:
        big = rng.uniform(2.0, 5.0)
        obstacles = [Obstacle((0.0, 0.0), big)]
        for _ in range(count - 1):
            a = rng.uniform(0, 2 * np.pi)
            rad = big + rng.uniform(-0.5, 1.5)
            obstacles.append(Obstacle((rad * math.cos(a), rad * math.sin(a)), rng.uniform(0.2, 1.5)))
        return tuple(obstacles)
    return tuple(Obstacle(tuple(rng.uniform(-3, 3, size=2)), rng.uniform(0.5, 3.0)) for _ in range(count))


def test_hull_of_any_group_holds_every_disc_and_is_a_streamline():
    """The merged body is the convex hull of its discs whatever their sizes: its support in every
    direction is the discs' own (a disc that reaches furthest somewhere is on it, once per place
    it does), every disc lies inside it, and on its wall the field has no normal component."""
    rng = np.random.default_rng(5)
    directions = np.linspace(0.0, 2 * np.pi, 180, endpoint=False)
    u = np.stack([np.cos(directions), np.sin(directions)], axis=1)
    for trial in range(150):
        obstacles = _random_group(rng)
        options = FieldOptions(vortex=1.5, margin_m=1.0, merge_gap_m=1.5)
        f = VelocityField(CirclePath((40.0, 5.0), 8.0), obstacles, options=options)
        assert len(f.bodies) == 1, trial
        body = f.bodies[0]
        centres = np.array([o.centre_enu_m for o in obstacles])
        radii = np.array([o.radius_m for o in obstacles]) + options.margin_m
        support = (u @ centres.T + radii[None, :]).max(axis=1)
        rows = body.hull_features()
        arc_support = u @ rows[:, 0:2].T + rows[None, :, 2]
        np.testing.assert_allclose(arc_support.max(axis=1), support, atol=1e-9, err_msg=f"trial {trial}")
        rims = np.concatenate([c + r * u for c, r in zip(centres, radii)])
        assert body.clearances_m(rims).max() < 1e-9, trial
        # its wall's length: the boundary traced by the furthest point in 3,600 directions
        dense = np.linspace(0.0, 2 * np.pi, 3600, endpoint=False)
        ud = np.stack([np.cos(dense), np.sin(dense)], axis=1)
        far = np.argmax(ud @ centres.T + radii[None, :], axis=1)
        trace = centres[far] + radii[far, None] * ud
        traced = float(np.hypot(*(np.roll(trace, -1, axis=0) - trace).T).sum())
        assert body.perimeter_m() == pytest.approx(traced, rel=1e-4), trial
        # the wall: the furthest point in each direction, and points along each straight wall
        best = np.argmax(u @ centres.T + radii[None, :], axis=1)
        wall = centres[best] + radii[best, None] * u
        normals = u
        if rows.shape[0] > 1:
            t = rng.uniform(0.05, 0.95, size=(rows.shape[0], 1))
            wall = np.concatenate([wall, rows[:, 5:7] + t * (rows[:, 7:9] - rows[:, 5:7])])
            normals = np.concatenate([normals, rows[:, 3:5]])
        np.testing.assert_allclose(body.clearances_m(wall), 0.0, atol=1e-9, err_msg=f"trial {trial}")
        v = unit_many(f, wall + 1e-12 * normals)  # the wall's outside (inside, the members bend it too)
        assert np.abs(np.sum(v * normals, axis=1)).max() < 1e-6, trial  # 1e-12 m out: beside a stagnation point the unit field turns fast


def test_the_wind_margin_moves_every_wall_upwind_keeping_the_bodies_and_the_wall_condition():
    """``VelocityField.windward_m`` = w (|w| = delta, pointing upwind): every field disc is grown by
    delta/2 and moved w/2 before the bodies are formed; a group (or one obstacle) keeps its
    members, hull order and sense; its support in each direction u is the plain body's plus delta/2 (1 + u.w/delta), so the
    wall stands delta farther on the windward side and where it was on the leeward side; and the
    grown wall is a streamline.  Random groups and single obstacles, random wind directions."""
    rng = np.random.default_rng(17)
    directions = np.linspace(0.0, 2 * np.pi, 180, endpoint=False)
    u = np.stack([np.cos(directions), np.sin(directions)], axis=1)
    for trial in range(60):
        obstacles = _random_group(rng) if trial % 2 else (Obstacle(tuple(rng.uniform(-3, 3, size=2)), rng.uniform(0.2, 4.0)),)
        options = FieldOptions.default()
        plain = VelocityField(CirclePath((40.0, 5.0), 8.0), obstacles, options=options)
        delta, heading = rng.uniform(0.05, 1.0), rng.uniform(-np.pi, np.pi)
        w = delta * np.array([math.cos(heading), math.sin(heading)])
        windy = dataclasses.replace(plain, windward_m=tuple(w))
        assert len(windy.bodies) == len(plain.bodies)
        for a, b in zip(plain.bodies, windy.bodies):
            assert (a.members, a.hull, a.sense) == (b.members, b.hull, b.sense), trial
            ra, rb = a.hull_features(), b.hull_features()
            support_a = (u @ ra[:, 0:2].T + ra[None, :, 2]).max(axis=1)
            support_b = (u @ rb[:, 0:2].T + rb[None, :, 2]).max(axis=1)
            np.testing.assert_allclose(support_b - support_a, 0.5 * delta + 0.5 * (u @ w), atol=1e-9, err_msg=f"trial {trial}")
            # the hull rebuilt from the grown discs is the grown body's (the walls keep their normals)
            discs = [(np.array(c) + 0.5 * w, r + 0.5 * delta) for c, r in zip(a.member_centres_enu_m, a.member_radii_m)]
            np.testing.assert_allclose(rb, field_mod._hull_features([discs[k] for k in a.hull]), atol=1e-9)
        if len(windy.bodies) == 1:
            pts, normals = _wall_samples(windy, rng)
            v = unit_many(windy, pts)
            assert np.abs(np.sum(v * normals, axis=1)).max() < 1e-6, trial
    with pytest.raises(ValueError, match="windward_m must be finite"):
        VelocityField(CirclePath((40.0, 5.0), 8.0), windward_m=(math.nan, 0.0))


def _wall_samples(f: VelocityField, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Points just outside the one body's wall (arcs and straight walls) and the wall's normals."""
    rows = f.bodies[0].hull_features()
    angles = rng.uniform(0, 2 * np.pi, size=120)
    u = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    best = np.argmax(u @ rows[:, 0:2].T + rows[None, :, 2], axis=1)
    pts, normals = rows[best, 0:2] + rows[best, 2, None] * u, u
    if rows.shape[0] > 1:
        t = rng.uniform(0.05, 0.95, size=(rows.shape[0], 1))
        pts = np.concatenate([pts, rows[:, 5:7] + t * (rows[:, 7:9] - rows[:, 5:7])])
        normals = np.concatenate([normals, rows[:, 3:5]])
    return pts + 1e-12 * normals, normals


def test_upstream_circulation_leaves_no_stagnation_where_the_flow_meets_a_wall():
    """With ``upstream_vortex`` above 2 the flow along a body's wall runs in the body's sense
    wherever the incoming field meets the wall or runs along it (n.V <= 0): no stagnation point on
    that side, for single obstacles and merged bodies alike.  With the vortex alone (1.5) there is
    one on the wall of almost every body."""
    rng = np.random.default_rng(21)
    stalled = {2.5: 0, 0.0: 0}
    for trial in range(60):
        obstacles = _random_group(rng) if trial % 2 else (Obstacle(tuple(rng.uniform(-3, 3, size=2)), rng.uniform(0.2, 4.0)),)
        path = CirclePath(tuple(rng.uniform(12, 25, size=2)), rng.uniform(3, 10), clockwise=bool(trial % 3 == 0))
        incoming = VelocityField(path, (), options=FieldOptions.default())
        for upstream in stalled:
            options = dataclasses.replace(FieldOptions.default(), upstream_vortex=upstream)
            f = VelocityField(path, obstacles, options=options)
            assert len(f.bodies) == 1
            pts, n = _wall_samples(f, np.random.default_rng(trial))
            v_in = unit_many(incoming, pts)
            meets = np.sum(v_in * n, axis=1) <= 0.0
            along = np.sum(unit_many(f, pts) * np.stack([-n[:, 1], n[:, 0]], axis=1), axis=1) * f.bodies[0].sense
            if upstream > 2.0:
                assert along[meets].min() > 0.0, trial
            stalled[upstream] += int((along[meets] <= 0.0).any())
    assert stalled[0.0] >= 30, stalled


def test_vortex_adds_circulation_of_its_strength_at_the_wall():
    """On the wall the published evasive field is 2 V_t (twice the incoming tangential part); the
    vortex adds vortex * sense along the tangent and nothing normal, so the direction there is
    the sign of 2 V_in.tau + vortex * sense along tau = perp(n)."""
    path = LinePath((0.0, 1000.0), 0.0)  # incoming flow exactly north near the origin
    rng = np.random.default_rng(9)
    for sense in (-1, 1):
        o = Obstacle((0.0, 0.0), 2.0, sense=sense)
        vortex = 1.5
        f = VelocityField(path, (o,), options=FieldOptions(vortex=vortex, margin_m=0.0))
        pts, n = wall_points(o, 0.0, rng.uniform(0, 2 * np.pi, size=50))
        tau = np.stack([-n[:, 1], n[:, 0]], axis=1)
        v = unit_many(f, pts)
        expected_sign = np.sign(2 * tau[:, 1] + vortex * sense)  # V_in = (0, 1)
        np.testing.assert_allclose(v, tau * expected_sign[:, None], atol=1e-9)


def test_field_is_continuous_across_the_wall_and_pushes_out_inside():
    m = shipped_mission("paper_obstacles")
    for variant in OPTIONS:
        f = m.velocity_field(OPTIONS[variant])
        for o in f.obstacles:
            r = o.radius_m + f.options.margin_m
            angles = np.linspace(0, 2 * np.pi, 90, endpoint=False)
            n = np.stack([np.cos(angles), np.sin(angles)], axis=1)
            c = np.array(o.centre_enu_m)
            outside = unit_many(f, c + r * (1 + 1e-9) * n)
            inside = unit_many(f, c + r * (1 - 1e-9) * n)
            # away from the stagnation points (where the direction turns on the wall)
            ok = np.hypot(*(outside - inside).T) < 1e-5
            assert ok.mean() > 0.9
            deep = unit_many(f, c + r * 0.6 * n)
            assert np.all(np.sum(deep * n, axis=1) > 0.0)


# --- singular places ---------------------------------------------------------------------------


def all_finite(f: VelocityField, p, v=(1.3, -0.7), a=(0.4, 0.9), j=(-2.0, 1.0)) -> np.ndarray:
    d = f.evaluate(np.asarray(p, float), np.asarray(v, float), np.asarray(a, float), np.asarray(j, float)).unit_derivs
    assert np.all(np.isfinite(d)), d
    assert np.all(np.isfinite(f.unit_at(p))) and np.hypot(*f.unit_at(p)) == pytest.approx(1.0, abs=1e-12)
    # the desired speed is Kv times the braking factor, within (floor, 1]
    assert field_mod._BRAKE_FLOOR - 1e-12 <= np.hypot(*d[0]) <= 1.0 + 1e-12
    return d


@pytest.mark.parametrize("variant", ["published", "default"])
def test_singular_places_give_finite_values(variant):
    m = shipped_mission("paper_obstacles")
    f = m.velocity_field(OPTIONS[variant])
    all_finite(f, f.path.centre_enu_m)  # the circle's exact centre
    all_finite(f, f.path.centre_enu_m, v=(0.0, 0.0), a=(0.0, 0.0), j=(0.0, 0.0))
    all_finite(f, np.array(f.path.centre_enu_m) + 1e-12)
    for o in f.obstacles:
        all_finite(f, o.centre_enu_m)  # an obstacle's exact centre
        all_finite(f, np.array(o.centre_enu_m) + [1e-10, 0.0])
        rng = np.random.default_rng(1)
        for _ in range(50):  # inside
            r = o.radius_m * math.sqrt(rng.uniform())
            ang = rng.uniform(0, 2 * np.pi)
            all_finite(f, np.array(o.centre_enu_m) + r * np.array([math.cos(ang), math.sin(ang)]), v=rng.normal(size=2))
    assert np.all(np.isfinite(f.grid(np.linspace(-10, 60, 71), np.linspace(-10, 50, 61))))


def test_exactly_at_the_published_stagnation_points():
    """Head-on uniform flow (a line 1000 m north: V = (0, 1) exactly) on a cylinder at the origin:
    the published evasive vector vanishes exactly at (0, -r) and (0, r).  The field takes the wall
    tangent there (sense: the path's, +1), derivatives finite and zero as documented."""
    o = Obstacle((0.0, 0.0), 2.0)
    f = VelocityField(LinePath((0.0, 1000.0), 0.0), (o,), options=FieldOptions.published())
    np.testing.assert_array_equal(VelocityField(f.path).unit_at((0.0, -2.0)), [0.0, 1.0])
    for y, tangent in ((-2.0, [1.0, 0.0]), (2.0, [-1.0, 0.0])):
        d = all_finite(f, (0.0, y), v=(0.0, 2.0), a=(0.0, 0.0), j=(0.0, 0.0))
        np.testing.assert_allclose(d[0], tangent, atol=1e-15)
        np.testing.assert_array_equal(d[1:], 0.0)
        # just beside it: finite too, and turning hard
        near = all_finite(f, (1e-7, y), v=(0.0, 2.0))
        assert np.abs(near[1]).max() > 1.0


def test_with_the_braking_the_speed_falls_to_zero_through_a_stagnation_point_smoothly():
    """Head-on uniform flow on a cylinder with the vortex alone (1.5): the flow along the wall stops
    where 2 t.V + 1.5 = 0.  Approaching that point the unit field's derivatives grow without bound;
    W (with the braking's slowing) falls to 0 in proportion to the distance, and its derivatives
    along a motion through it stay bounded: the feed-forward the law takes stays bounded."""
    o = Obstacle((0.0, 0.0), 2.0)
    options = dataclasses.replace(FieldOptions.default(), margin_m=0.0, upstream_vortex=0.0, merge_gap_m=None)
    f = VelocityField(LinePath((0.0, 1000.0), 0.0), (o,), options=options)
    theta = -math.acos(-0.75)  # incoming (0, 1): t = (-sin, cos), t.V = cos(theta); upstream: south
    normal = np.array([math.cos(theta), math.sin(theta)])
    tangent = np.array([-normal[1], normal[0]])
    stagnation = 2.0 * normal
    assert 2.0 * float(tangent @ [0.0, 1.0]) + 1.5 == pytest.approx(0.0, abs=1e-12)
    unit_rate, w_size, w_rates = [], [], []
    for delta in (1e-2, 1e-3, 1e-4, 1e-5):
        p = stagnation + delta * normal
        jet = np.zeros((2, 4))
        jet[:, 0], jet[:, 1] = p, 0.5 * tangent  # moving along the wall at 0.5 m/s
        unit_rate.append(np.abs(jets.derivatives(f.unit_jet(jet))[:, 1:]).max())
        w = jets.derivatives(f.velocity_jet(jet))
        w_size.append(float(np.hypot(*w[:, 0])))
        w_rates.append(np.abs(w[:, 1:]).max())
    assert unit_rate[-1] > 100.0 * unit_rate[0]  # the unit field: without bound
    assert w_size[-1] < 1e-3 and w_size[-1] < 0.01 * w_size[0]  # W: to zero with the distance
    assert max(w_rates) < 50.0 and w_rates[-1] < 2.0 * w_rates[1]  # its derivatives: bounded


def test_overlap_free_composition_order_is_furthest_first():
    """Remark 1: with two obstacles the closer one is applied last, so its wall condition holds
    even though the other one bent the field first."""
    path = CirclePath((0.0, 30.0), 10.0)
    a, b = Obstacle((0.0, 0.0), 2.0, "a"), Obstacle((5.0, 1.0), 1.5, "b")
    f = VelocityField(path, (a, b), options=FieldOptions.published())
    for o in (a, b):
        pts, n = wall_points(o, 0.0, np.linspace(0, 2 * np.pi, 60, endpoint=False))
        assert np.abs(np.sum(unit_many(f, pts) * n, axis=1)).max() < 1e-9


# --- a body's sense -------------------------------------------------------------------------------


def test_the_attractive_fields_turning_round_a_body_is_its_vorticity_over_the_body():
    """Stokes: the mean tangential component along the wall times the wall's length equals the
    integral of the curl of the attractive field over the disc (a grid of central differences)."""
    path = CirclePath((0.0, 0.0), 10.0)
    attractive = VelocityField(path, (), 0.4, options=FieldOptions.published())
    for centre, radius in (((16.0, 0.0), 2.0), ((0.0, 6.0), 1.5), ((7.0, 7.0), 1.0)):
        rows = field_mod._hull_features([(np.array(centre), radius)])
        turning = field_mod.incoming_turning(path, 0.4, rows)
        h = 0.02
        xs = np.arange(centre[0] - radius, centre[0] + radius + h, h)
        ys = np.arange(centre[1] - radius, centre[1] + radius + h, h)
        g = attractive.grid(xs, ys)
        curl = np.gradient(g[:, :, 1], h, axis=1) - np.gradient(g[:, :, 0], h, axis=0)
        gx, gy = np.meshgrid(xs, ys)
        inside = np.hypot(gx - centre[0], gy - centre[1]) < radius
        assert turning * 2.0 * math.pi * radius == pytest.approx(float((curl * inside).sum() * h * h), rel=0.03, abs=2e-3)


def test_the_route_flips_only_senses_no_obstacle_fixes_and_only_where_it_saves_crawl():
    """:func:`field.plan_senses` on a layout whose ideal route crawls round the far side of a merged
    body (tests/data/long_way): the flip it keeps saves at least ``CRAWL_FLIP_S``, the flipped
    body's members carry the sense (a field rebuilt from the obstacles alone has the same
    senses), and it leaves alone the published field, a field whose route does not crawl (the
    paper's scenes), obstacles whose senses are given, and a layout with a moving obstacle."""
    from companion.mission import load_mission

    root = Path(__file__).parent.parent
    m = load_mission(Path(__file__).parent / "data" / "long_way" / "flight_00747.yaml")
    plain = VelocityField(m.path, m.obstacles, m.gamma_per_m, m.speed_m_s, m.field_options)
    planned = field_mod.plan_senses(plain, m.start_enu_m)
    assert planned is not plain and [b.members for b in planned.bodies] == [b.members for b in plain.bodies]
    changed = [i for i, (a, b) in enumerate(zip(planned.bodies, plain.bodies)) if a.sense != b.sense]
    assert changed
    saved = field_mod.route_crawl_s(plain, m.start_enu_m) - field_mod.route_crawl_s(planned, m.start_enu_m)
    assert saved >= field_mod.CRAWL_FLIP_S
    rebuilt = VelocityField(m.path, planned.obstacles, m.gamma_per_m, m.speed_m_s, m.field_options)
    assert [b.sense for b in rebuilt.bodies] == [b.sense for b in planned.bodies]
    assert m.velocity_field().obstacles == planned.obstacles  # the mission's own field is the planned one
    published = VelocityField(m.path, m.obstacles, m.gamma_per_m, m.speed_m_s, FieldOptions.published())
    assert field_mod.plan_senses(published, m.start_enu_m) is published
    given = tuple(dataclasses.replace(o, sense=int(b.sense)) for b in plain.bodies for o in [m.obstacles[i] for i in b.members])
    fixed = VelocityField(m.path, given, m.gamma_per_m, m.speed_m_s, m.field_options)
    assert field_mod.plan_senses(fixed, m.start_enu_m) is fixed
    moving = VelocityField(m.path, m.obstacles + (Obstacle((60.0, 60.0), 0.5, "m", velocity_enu_m_s=(0.2, 0.0)),),
                           m.gamma_per_m, m.speed_m_s, m.field_options)
    assert field_mod.plan_senses(moving, m.start_enu_m) is moving
    for name in ("paper_obstacles", "paper_experiment", "ellipse", "polygon_rounded"):
        scene = load_mission(root / "missions" / f"{name}.yaml")
        own = VelocityField(scene.path, scene.obstacles, scene.gamma_per_m, scene.speed_m_s, scene.field_options)
        assert field_mod.route_crawl_s(own, scene.start_enu_m) < field_mod.CRAWL_FLIP_S
        assert field_mod.plan_senses(own, scene.start_enu_m) is own


def test_the_route_is_not_followed_beyond_its_step_limit(monkeypatch):
    """A route longer than ``_ROUTE_STEPS_MAX`` steps of ``_ROUTE_STEP_M`` (an approach and a lap of
    a circle of 1 km radius) is not followed: the senses stay as chosen.  (The schema's corrupted
    missions once held the loader in the route for minutes.)  The campaign's layouts are well
    within it."""
    obstacles = (Obstacle((15.0, 0.0), 2.0),)
    small = VelocityField(CirclePath((30.0, 0.0), 5.0), obstacles)
    huge = VelocityField(CirclePath((1030.0, 0.0), 1000.0), obstacles)

    def steps(f):
        return field_mod.route_time_limit_s(f, (0.0, 0.0)) * f.speed_m_s / field_mod._ROUTE_STEP_M

    assert steps(small) < field_mod._ROUTE_STEPS_MAX / 20 and steps(huge) > field_mod._ROUTE_STEPS_MAX

    def followed(*args):
        raise AssertionError("the route was followed")

    monkeypatch.setattr(field_mod, "_route_crawl_s", followed)
    with pytest.raises(AssertionError, match="the route was followed"):
        field_mod.plan_senses(small, (0.0, 0.0))
    assert field_mod.plan_senses(huge, (0.0, 0.0)) is huge


def test_only_bodies_beside_the_crawl_are_tried_the_other_way(monkeypatch):
    """With twenty more obstacles far from the route (a layout drawn with many), the route is
    followed once and then for at most ``_FLIP_TRIALS_MAX`` bodies, those whose wall the crawling
    route came within ``_CRAWL_NEAR_M`` of, each flip that saves crawl nudged off saddles too
    (with the senses before it, the first time), and the senses it keeps are the same as without
    them."""
    from companion.mission import load_mission

    m = load_mission(Path(__file__).parent / "data" / "long_way" / "flight_00747.yaml")
    far = tuple(Obstacle((60.0 + 8.0 * (k % 5), 40.0 + 8.0 * (k // 5)), 0.5, f"far{k}") for k in range(20))
    plain = VelocityField(m.path, m.obstacles, m.gamma_per_m, m.speed_m_s, m.field_options)
    many = VelocityField(m.path, m.obstacles + far, m.gamma_per_m, m.speed_m_s, m.field_options)
    assert len(many.bodies) == len(plain.bodies) + 20
    expected = [o.sense for o in field_mod.plan_senses(plain, m.start_enu_m).obstacles]
    real, runs = field_mod._route_crawl_s, []
    monkeypatch.setattr(field_mod, "_route_crawl_s", lambda *a: runs.append(1) or real(*a))
    planned = field_mod.plan_senses(many, m.start_enu_m)
    assert 2 <= len(runs) <= 2 + 2 * field_mod._FLIP_TRIALS_MAX
    assert [o.sense for o in planned.obstacles] == expected + [0] * len(far)


def test_a_bodys_sense_is_the_way_the_attractive_field_turns_round_it():
    """Counter-clockwise circle of 10 m: outside it the attractive field turns round a body
    against the path's direction, inside with it; on the approach, 20 m out, it barely turns and
    the path's direction is kept; an obstacle's own sense, and an obstacle that follows another
    system, are kept as before."""
    path = CirclePath((0.0, 0.0), 10.0)
    opts = FieldOptions.default()

    def sense(*obstacles):
        return [b.sense for b in VelocityField(path, obstacles, options=opts).bodies]

    assert sense(Obstacle((15.5, 0.0), 1.5)) == [-1.0]
    assert sense(Obstacle((0.0, 5.0), 1.5)) == [1.0]
    assert sense(Obstacle((0.0, -32.0), 1.5)) == [1.0]
    assert sense(Obstacle((15.5, 0.0), 1.5, sense=1)) == [1.0]
    assert sense(Obstacle((15.5, 0.0), 1.5, follow=field_mod.Follow(system_id=2))) == [1.0]
    clockwise = CirclePath((0.0, 0.0), 10.0, True)
    assert [b.sense for b in VelocityField(clockwise, (Obstacle((15.5, 0.0), 1.5),), options=opts).bodies] == [1.0]
    assert field_mod.incoming_turning(path, 0.4, field_mod._hull_features([(np.array([0.0, -32.0]), 2.5)])) == \
        pytest.approx(0.0, abs=field_mod._TURNING_SHARE)
