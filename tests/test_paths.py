"""The rounded polygon and the ellipse (companion.core.field): the signed distance and normal
kernels' time derivatives against finite differences along trajectories crossing the path, its
corners and the ellipse's ends; the signed distance's properties; the ellipse's Newton residual;
the mission loader's errors for bad polygons and ellipses; laps on every closed path; and one short
offline flight per new path.

Finite differences: an 8th-order central stencil (9 points, step 5 ms) of the kernel's value along
the cubic ``p(t) = p + v t + a t^2/2 + j t^3/6``.  A stencil is used only where every point of it is
on the same piece (the same segment or arc of the polygon; the same side of the ellipse's medial
axis): across the normal line at a join the curvature jumps, so the second derivative of s does
(the kernels' docstrings say so), and the jets are each side's.
"""

from __future__ import annotations

import dataclasses
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from companion.app.flightlog import field_meta
from companion.app.simulate import SimulationSetup, simulate
from companion.core import field as field_mod
from companion.core import jets
from companion.core.field import (
    CirclePath,
    EllipsePath,
    FieldOptions,
    RoundedPolygonPath,
    VelocityField,
    path_from_meta,
)
from companion.mission import EndCondition, MissionError, load_mission
from companion.mission.progress import Progress, advance, end_reached, track
from tests.numerics import fd_weights

STENCIL = np.arange(-4, 5)
WEIGHTS = {k: fd_weights(STENCIL, k) for k in (1, 2, 3)}
STEP_S = 5e-3

CONVEX = RoundedPolygonPath(((0.0, 0.0), (20.0, 0.0), (24.0, 12.0), (4.0, 16.0)), 3.0)
NOTCHED = RoundedPolygonPath(((8.0, -10.0), (32.0, -10.0), (32.0, 10.0), (20.0, 2.0), (8.0, 10.0)), 2.5, clockwise=True)
ELLIPSE = EllipsePath((5.0, -3.0), 12.0, 4.0, 0.6)
ROUND_ELLIPSE = EllipsePath((0.0, 0.0), 6.0, 6.0)
PATHS = {"convex": CONVEX, "notched": NOTCHED, "ellipse": ELLIPSE}


def kernel(path, pos_jet: np.ndarray):
    return field_mod._path_kernel(path.kind, path.kernel_params(), np.ascontiguousarray(pos_jet, dtype=float))


def state_jet(p, v, a, j) -> np.ndarray:
    return np.column_stack((p, v, np.asarray(a) / 2.0, np.asarray(j) / 6.0))


def branch(path, point) -> tuple:
    """Which formula holds at a point: the polygon's piece, the ellipse's side of its medial axis."""
    if isinstance(path, RoundedPolygonPath):
        return (field_mod._polygon_piece(path.kernel_params(), float(point[0]), float(point[1])),)
    t = field_mod._ellipse_parameter_jet(path.kernel_params(), np.asarray(point, dtype=float).reshape(2, 1).copy())[0][0]
    return (round(math.sin(t) * 1e3) > 0,) if abs(math.cos(t)) < 0.3 else (round(math.cos(t) * 1e3) > 0,)


def values(path, pts: np.ndarray) -> np.ndarray:
    """(s, nx, ny) at each point."""
    out = []
    for x, y in pts:
        s, n = kernel(path, np.array([[x], [y]]))
        out.append([s[0], n[0, 0], n[1, 0]])
    return np.array(out)


def trajectory_states(path, rng, count: int, spread_m: float = 3.0):
    """States near the path, heading across it, with random acceleration and jerk; a third of
    them at the polygon's joins (corners) or the ellipse's ends (its tightest turns)."""
    pts = path.points_enu_m(400)
    special = []
    if isinstance(path, RoundedPolygonPath):
        rows = path._rows
        special = [r[1:3] for r in rows if r[0] == 0.0] + [r[3:5] for r in rows if r[0] == 0.0]
    else:
        a, c, s = path.semi_major_m, math.cos(path.major_heading_enu_rad), math.sin(path.major_heading_enu_rad)
        special = [np.array(path.centre_enu_m) + k * a * np.array([c, s]) for k in (-1.0, 1.0)]
    for i in range(count):
        if i % 3 == 0:  # at a corner's join or an end of the ellipse, on the path or near it
            base = special[(i // 3) % len(special)]
            p = base + path.normal(base) * rng.uniform(-0.03, 0.03) if i % 2 else base + rng.uniform(-1.0, 1.0, 2)
        elif i % 3 == 1:  # on the path, within the stencil's reach: it crosses the path
            base = pts[rng.integers(len(pts))]
            p = base + path.normal(base) * rng.uniform(-0.03, 0.03)
        else:
            p = pts[rng.integers(len(pts))] + rng.uniform(-spread_m, spread_m, 2)
        n = path.normal(p)
        v = -2.0 * n * math.copysign(1.0, path.signed_distance_m(p)) + rng.normal(0.0, 1.0, 2)
        yield p, v, rng.normal(0.0, 2.0, 2), rng.normal(0.0, 4.0, 2)


@pytest.mark.parametrize("name", list(PATHS))
def test_kernel_derivatives_match_finite_differences_across_the_path(name):
    path = PATHS[name]
    rng = np.random.default_rng(7)
    checked = crossing = 0
    worst = 0.0
    for p, v, a, j in trajectory_states(path, rng, 90):
        times = STENCIL * STEP_S
        pts = p + v * times[:, None] + a * times[:, None] ** 2 / 2 + j * times[:, None] ** 3 / 6
        if len({branch(path, q) for q in pts}) != 1:
            continue
        sv = values(path, pts)
        crossing += np.sign(sv[0, 0]) != np.sign(sv[-1, 0])
        s, nrm = kernel(path, state_jet(p, v, a, j))
        exact = np.vstack((jets.derivatives(s), jets.derivatives(nrm)))  # rows s, nx, ny; columns order 0..3
        for k in (1, 2, 3):
            fd = WEIGHTS[k] @ sv / STEP_S**k
            err = np.abs(exact[:, k] - fd) / np.maximum(np.abs(fd), 1.0)
            worst = max(worst, float(err.max()))
        np.testing.assert_allclose(exact[:, 0], sv[4], atol=1e-12)
        checked += 1
    assert checked >= 50 and crossing >= 5, (checked, crossing)
    assert worst < 2e-5, worst


@pytest.mark.parametrize("name", ["convex", "ellipse"])
def test_field_derivatives_on_the_new_paths_match_finite_differences(name):
    """The composed field (no obstacles, smooth blend) is path-agnostic: its derivatives on the
    new paths are those of the kernels pushed through (35)."""
    path = PATHS[name]
    f = VelocityField(path, (), 0.4, 2.0, dataclasses.replace(FieldOptions.published(), smooth_blend=True))
    rng = np.random.default_rng(3)
    checked = 0
    for p, v, a, j in trajectory_states(path, rng, 20):
        times = STENCIL * STEP_S
        pts = p + v * times[:, None] + a * times[:, None] ** 2 / 2 + j * times[:, None] ** 3 / 6
        if len({branch(path, q) for q in pts}) != 1:
            continue
        w = np.array([f.velocity_at(q) for q in pts])
        sample = f.evaluate(p, v, a, j)
        exact = sample.unit_derivs  # row k: the k-th derivative
        for k in (1, 2, 3):
            fd = WEIGHTS[k] @ w / STEP_S**k
            np.testing.assert_allclose(exact[k], fd, rtol=2e-5, atol=2e-5)
        checked += 1
    assert checked >= 10


def test_ellipse_newton_converges_in_every_jet_coefficient():
    """The closest point's parameter after the fixed Newton steps solves f(t) = 0 to rounding in
    all four Taylor coefficients, and another step changes nothing."""
    a, b = ELLIPSE.semi_major_m, ELLIPSE.semi_minor_m
    rng = np.random.default_rng(11)
    for p, v, acc, j in trajectory_states(ELLIPSE, rng, 40, spread_m=5.0):
        pj = state_jet(p, v, acc, j)
        t, u, w = field_mod._ellipse_parameter_jet(ELLIPSE.kernel_params(), pj)
        st, ct = jets.sincos(t)
        residual = jets.mul(st, ct) * (a * a - b * b) - jets.mul(u, st) * a + jets.mul(w, ct) * b
        scale = a * (abs(u[0]) + abs(w[0]) + a) * (1.0 + np.abs(pj[:, 1:]).max()) ** 3
        assert np.abs(residual).max() < 1e-13 * scale, residual
        df = (jets.mul(ct, ct) - jets.mul(st, st)) * (a * a - b * b) - jets.mul(u, ct) * a - jets.mul(w, st) * b
        step = jets.div(residual, df)
        assert np.abs(step).max() < 1e-12 * (1.0 + np.abs(t).max())


@pytest.mark.parametrize("name", list(PATHS))
def test_signed_distance_is_a_distance_zero_on_the_path_and_signed_by_the_side(name):
    path = PATHS[name]
    boundary = path.points_enu_m(6000)
    on = path.signed_distances_m(boundary)
    assert np.abs(on).max() < 1e-9
    rng = np.random.default_rng(5)
    lo, hi = boundary.min(axis=0) - 6.0, boundary.max(axis=0) + 6.0
    pts = rng.uniform(lo, hi, (400, 2))
    s = path.signed_distances_m(pts)
    brute = np.array([np.hypot(*(boundary - q).T).min() for q in pts])
    spacing = path.length_m() / len(boundary)
    assert np.abs(np.abs(s) - brute).max() < spacing  # the samples are that far apart
    # inside by ray casting against the densely sampled boundary
    x, y = boundary[:, 0], boundary[:, 1]
    x2, y2 = np.roll(x, -1), np.roll(y, -1)
    for q, sq in zip(pts, s):
        if abs(sq) < 0.05:
            continue
        cross = ((y > q[1]) != (y2 > q[1])) & (q[0] < x + (q[1] - y) * (x2 - x) / (y2 - y + 1e-300))
        assert (sq < 0) == bool(cross.sum() % 2), q
    # |grad s| = 1 and grad s = n, off the medial axis
    h = 1e-6
    for q in pts[:150]:
        if len({branch(path, q + d) for d in ((h, 0), (-h, 0), (0, h), (0, -h), (0, 0))}) != 1:
            continue
        grad = np.array([path.signed_distance_m(q + (h, 0)) - path.signed_distance_m(q - (h, 0)),
                         path.signed_distance_m(q + (0, h)) - path.signed_distance_m(q - (0, h))]) / (2 * h)
        assert np.hypot(*grad) == pytest.approx(1.0, abs=1e-6)
        np.testing.assert_allclose(grad, path.normal(q), atol=1e-6)


@pytest.mark.parametrize("path", [CONVEX, NOTCHED])
def test_s_and_n_are_continuous_across_the_joins_of_segments_and_arcs(path):
    for r in path._rows:
        if r[0] != 0.0:
            continue
        tangent = (r[3:5] - r[1:3]) / r[7]
        for join in (r[1:3], r[3:5]):
            for offset in (-1.5, -0.3, 0.0, 0.4, 2.0):
                q = join + offset * r[5:7]
                before, after = q - 1e-7 * tangent, q + 1e-7 * tangent
                assert path.signed_distance_m(before) == pytest.approx(path.signed_distance_m(after), abs=1e-6)
                np.testing.assert_allclose(path.normal(before), path.normal(after), atol=1e-6)
    # and the two pieces either side of a join really are different formulas there
    pieces = {branch(path, p) for p in path.points_enu_m(500)}
    assert len(pieces) == len(path._rows)


def test_singular_places_give_finite_values_and_unit_normals():
    places = [(ELLIPSE, ELLIPSE.centre_enu_m), (ROUND_ELLIPSE, (0.0, 0.0))]
    a, b = ELLIPSE.semi_major_m, ELLIPSE.semi_minor_m
    c, s = math.cos(ELLIPSE.major_heading_enu_rad), math.sin(ELLIPSE.major_heading_enu_rad)
    for k in (-1.0, 1.0):  # the centres of curvature of the major axis' ends, and the medial axis
        for along in ((a * a - b * b) / a, 0.5 * (a * a - b * b) / a):
            places.append((ELLIPSE, tuple(np.array(ELLIPSE.centre_enu_m) + k * along * np.array([c, s]))))
    for path in (CONVEX, NOTCHED):
        places += [(path, tuple(r[1:3])) for r in path._rows if r[0] == 1.0]  # arc centres
        places.append((path, tuple(np.mean(path.vertices_enu_m, axis=0))))
    for path, q in places:
        s_jet, n_jet = kernel(path, state_jet(q, (1.0, 0.5), (0.2, 0.1), (0.0, 0.3)))
        assert np.isfinite(s_jet).all() and np.isfinite(n_jet).all(), (path, q)
        assert np.hypot(*n_jet[:, 0]) == pytest.approx(1.0)
    # on the ellipse's medial axis the normal is that of the closest point with sin t > 0
    n = ELLIPSE.normal(ELLIPSE.centre_enu_m)
    assert n @ np.array([-s, c]) == pytest.approx(1.0)  # the outward normal at (0, b)


def test_the_ellipse_s_distance_is_euclidean_not_algebraic():
    """Off the minor axis' end, |s| is the distance to the closest point, not the level-set value."""
    e = EllipsePath((0.0, 0.0), 10.0, 2.0)
    q = (0.0, 5.0)
    assert e.signed_distance_m(q) == pytest.approx(3.0, abs=1e-12)
    q = (10.0 + 0.7, 0.0)
    assert e.signed_distance_m(q) == pytest.approx(0.7, abs=1e-12)
    q = (3.0, 1.0)  # inside: the distance to 4000 samples of the boundary
    pts = e.points_enu_m(200_000)
    assert e.signed_distance_m(q) == pytest.approx(-np.hypot(*(pts - q).T).min(), abs=1e-6)


@pytest.mark.parametrize("path", [CirclePath((3.0, 4.0), 6.0), CirclePath((3.0, 4.0), 6.0, True), CONVEX, NOTCHED,
                                  ELLIPSE, dataclasses.replace(ELLIPSE, clockwise=True)])
def test_laps_count_on_every_closed_path_in_its_direction_of_travel(path):
    forward = path.points_enu_m(900)
    if path.direction < 0:
        forward = forward[::-1]
    track = np.vstack([forward] * 2 + [forward[:450]])
    # a little off the path, within the 0.5 m at which counting starts
    track = track + 0.3 * np.array([path.normal(p) for p in track])
    progress = Progress()
    for p in track:
        progress = advance(progress, path, p, 0.02)
    assert progress.laps == pytest.approx(2.5, abs=0.01)
    back = Progress()
    for p in track[::-1][:900]:
        back = advance(back, path, p, 0.02)
    assert back.laps == pytest.approx(-1.0, abs=0.01)


@pytest.mark.parametrize("path", [CirclePath((3.0, 4.0), 6.0, True), NOTCHED, ELLIPSE])
def test_progress_tracked_in_chunks_is_the_tick_by_tick_progress_and_stops_at_the_end(path):
    """simulate checks the end condition between chunks of ticks (progress.track); the laps and
    the tick at which 1.5 laps are reached are those of one advance a tick."""
    forward = path.points_enu_m(600)
    if path.direction < 0:
        forward = forward[::-1]
    approach = forward[0] + np.linspace(3.0, 0.0, 40)[:, None] * path.normal(forward[0])  # counting starts within 0.5 m
    track_pts = np.vstack([approach, forward, forward])
    end = EndCondition(laps=1.5)
    one, first_end = Progress(), None
    for i, p in enumerate(track_pts):
        one = advance(one, path, p, 0.02)
        if first_end is None and end_reached(end, one):
            first_end, at_end = i, one
    assert first_end is not None and at_end.laps == pytest.approx(1.5, abs=0.01)
    chunked, found = Progress(), -1
    for start in range(0, len(track_pts), 50):
        chunked, at = track(chunked, path, track_pts[start : start + 50], 0.02, end)
        if at >= 0:
            found = start + at
            break
    assert found == first_end
    assert chunked == at_end
    assert track(Progress(), path, track_pts, 0.02)[0] == one  # no end: through all the points


def test_a_path_survives_the_flight_log_metadata():
    for path in (CONVEX, NOTCHED, ELLIPSE, CirclePath((1.0, 2.0), 3.0, True)):
        meta = field_meta(VelocityField(path))
        assert path_from_meta(meta["path"]) == path


# --- the mission loader ---------------------------------------------------------------------------

POLYGON = """\
name: poly
start: {east_m: 0, north_m: 0}
altitude_m: 5
path:
  rounded_polygon:
    vertices:
      - {east_m: 10, north_m: -10}
      - {east_m: 30, north_m: -10}
      - {east_m: 30, north_m: 10}
      - {east_m: 10, north_m: 10}
field: {speed_m_s: 2}
end: {laps: 1}
"""

ELLIPSE_YAML = """\
name: ell
start: {east_m: 0, north_m: 0}
altitude_m: 5
path:
  ellipse: {centre: {east_m: 20, north_m: 0}, semi_major_m: 12, semi_minor_m: 6, heading_deg: 90}
field: {speed_m_s: 2}
end: {laps: 1}
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "m.yaml"
    path.write_text(textwrap.dedent(text))
    return path


def problem(path: Path, line: int, field: str, *words: str) -> str:
    with pytest.raises(MissionError) as info:
        load_mission(path)
    prefix = f"{path}:{line}: {field}: "
    found = [t for t in str(info.value).splitlines() if t.startswith(prefix)]
    assert found, f"no {prefix!r} in {info.value}"
    for w in words:
        assert w in found[0], (w, found[0])
    return found[0]


def test_a_rounded_polygon_loads_with_the_smallest_turn_as_its_default_radius(tmp_path):
    m = load_mission(write(tmp_path, POLYGON))
    assert isinstance(m.path, RoundedPolygonPath)
    least = 2.0**2 / m.turn_accel_m_s2
    assert least <= m.path.corner_radius_m < least + 0.01
    assert m.path.vertices_enu_m[0] == (10.0, -10.0) and m.path.direction == 1.0
    # four right-angle corners: each takes 2R of straight edge and gives a quarter circle back
    assert m.path.length_m() == pytest.approx(80.0 - (8 - 2 * math.pi) * m.path.corner_radius_m)


def test_a_corner_radius_below_the_smallest_turn_is_refused_with_the_minimum(tmp_path):
    path = write(tmp_path, POLYGON.replace("    vertices:", "    corner_radius_m: 0.3\n    vertices:"))
    line = problem(path, 6, "path.rounded_polygon.corner_radius_m", "too tight for the lean limit", "0.3")
    least = math.ceil(4.0 / load_mission(write(tmp_path, POLYGON)).turn_accel_m_s2 * 100) / 100
    assert f"make corner_radius_m >= {least:g} m" in line


def test_edges_too_short_for_the_corner_arcs_are_refused_naming_the_vertex(tmp_path):
    text = POLYGON.replace("{east_m: 30, north_m: 10}", "{east_m: 30, north_m: -7}").replace(
        "    vertices:", "    corner_radius_m: 4\n    vertices:")
    problem(write(tmp_path, text), 10, "path.rounded_polygon.vertices[2]", "too short to hold the arcs", "<=")


def test_a_self_intersecting_polygon_is_refused(tmp_path):
    text = POLYGON.replace("{east_m: 30, north_m: 10}", "{east_m: 10, north_m: 10}X").replace(
        "      - {east_m: 10, north_m: 10}\n", "      - {east_m: 30, north_m: 10}\n").replace("X", "")
    problem(write(tmp_path, text), 10, "path.rounded_polygon.vertices[3]", "crosses edge", "must not intersect itself")


def test_a_polygon_needs_three_vertices_that_are_positions(tmp_path):
    text = POLYGON.replace("      - {east_m: 30, north_m: 10}\n      - {east_m: 10, north_m: 10}\n", "")
    problem(write(tmp_path, text), 6, "path.rounded_polygon.vertices", "at least 3")
    text = POLYGON.replace("{east_m: 30, north_m: 10}", "{east_m: 30}")
    problem(write(tmp_path, text), 9, "path.rounded_polygon.vertices[2].north_m", "missing")


def test_the_fence_must_hold_the_whole_polygon(tmp_path):
    text = POLYGON.replace("{east_m: 30, north_m: 10}", "{east_m: 175, north_m: 10}")  # its rounded corner reaches ~158 m
    problem(write(tmp_path, text), 5, "path.rounded_polygon", "outside the fence")


def test_an_ellipse_loads_with_its_heading_converted_once(tmp_path):
    m = load_mission(write(tmp_path, ELLIPSE_YAML))
    assert isinstance(m.path, EllipsePath)
    assert m.path.major_heading_enu_rad == pytest.approx(0.0)  # 90 deg clockwise from north is east
    assert m.path.signed_distance_m((32.0, 0.0)) == pytest.approx(0.0, abs=1e-12)
    assert m.path.signed_distance_m((20.0, 6.0)) == pytest.approx(0.0, abs=1e-12)


def test_bad_ellipses_are_refused_with_line_and_field(tmp_path):
    problem(write(tmp_path, ELLIPSE_YAML.replace("semi_minor_m: 6", "semi_minor_m: 13")), 5,
            "path.ellipse.semi_minor_m", "longer than semi_major_m")
    line = problem(write(tmp_path, ELLIPSE_YAML.replace("semi_minor_m: 6", "semi_minor_m: 1")), 5,
                   "path.ellipse.semi_minor_m", "too tight for the lean limit", "b^2/a")
    m = load_mission(write(tmp_path, ELLIPSE_YAML))
    least = math.ceil(math.sqrt(12.0 * 4.0 / m.turn_accel_m_s2) * 100) / 100
    assert f"make semi_minor_m >= {least:g} m" in line
    problem(write(tmp_path, ELLIPSE_YAML.replace("east_m: 20", "east_m: 145")), 5, "path.ellipse", "outside the fence")


def test_an_ellipse_wholly_inside_an_obstacle_is_refused(tmp_path):
    text = ELLIPSE_YAML + "obstacles:\n  - {centre: {east_m: 20, north_m: 0}, radius_m: 14}\n"
    problem(write(tmp_path, text), 5, "path.ellipse", "lies wholly inside")


# --- offline flights ------------------------------------------------------------------------------

SMALL_POLYGON = POLYGON.replace("east_m: 30", "east_m: 20").replace("north_m: 10}", "north_m: -2}").replace(
    "start: {east_m: 0, north_m: 0}", "start: {east_m: 8, north_m: -6}")
SMALL_ELLIPSE = ELLIPSE_YAML.replace("semi_major_m: 12, semi_minor_m: 6", "semi_major_m: 6, semi_minor_m: 3.5").replace(
    "start: {east_m: 0, north_m: 0}", "start: {east_m: 20, north_m: -5}")


@pytest.mark.parametrize("text", [SMALL_POLYGON, SMALL_ELLIPSE], ids=["rounded_polygon", "ellipse"])
def test_an_offline_flight_converges_onto_the_path_and_flies_its_laps(tmp_path, text):
    mission = load_mission(write(tmp_path, text))
    result = simulate(mission, SimulationSetup(fidelity="paper", record_rows=False))
    report = result.report
    assert report["status"] == "completed" and report["laps"] >= 1.0
    t, err = result.flown["t_s"], result.flown["path_error_m"]
    lap_s = mission.path.length_m() / mission.speed_m_s
    last = t >= t[-1] - lap_s / 2
    assert err[last].max() < 0.5  # on the path: the corners (at the least radius) cost up to a few tenths
    assert report["duration_s"] < lap_s + 20.0
