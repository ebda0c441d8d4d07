"""Taylor-jet arithmetic (companion.core.jets): every operation gives the Taylor coefficients of the
function of time it stands for, whatever the jet's length.

Two independent references: closed forms (exponentials, tanh of the identity, rotating vectors),
and high-order finite differences of the plain function along t for random compositions."""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from companion.core import jets
from tests.numerics import fd_weights

ORDER = 7  # jet length used below (value + 6 derivatives)
RNG_SEED = 20200233


def exp_jet(c: float, t0: float, n: int = ORDER, scale: float = 1.0) -> np.ndarray:
    """Taylor coefficients of scale * exp(c t) around t0."""
    return np.array([scale * math.exp(c * t0) * c**k / math.factorial(k) for k in range(n)])


def poly_jet(coeffs, n: int = ORDER) -> np.ndarray:
    """A jet from a few coefficients, zero-padded."""
    out = np.zeros(n)
    out[: len(coeffs)] = coeffs
    return out




STENCIL = np.arange(-5, 6)  # 11 points: 10th-order first derivative, 8th-order third
FD_WEIGHTS = {k: fd_weights(STENCIL, k) for k in (1, 2, 3)}


def fd_derivatives(f, h: float) -> np.ndarray:
    """(f, f', f'', f''') at t = 0 from central differences of the plain function f(t)."""
    values = np.array([f(t) for t in STENCIL * h])
    return np.array([values[len(STENCIL) // 2]] + [FD_WEIGHTS[k] @ values / h**k for k in (1, 2, 3)])


def random_jet(rng, n: int = ORDER) -> np.ndarray:
    """Random Taylor coefficients, decaying like 1/sqrt(k!) (a smooth function of t)."""
    return rng.normal(size=n) / np.array([math.factorial(k) for k in range(n)]) ** 0.5


def horner(c: np.ndarray, t: float) -> float:
    return float(np.polynomial.polynomial.polyval(t, c))


# --- closed forms -------------------------------------------------------------------------------


def test_mul_of_exponentials_is_the_exponential_of_the_sum():
    a, b = exp_jet(0.7, 0.3, scale=2.0), exp_jet(-1.9, 0.3, scale=-0.5)
    np.testing.assert_allclose(jets.mul(a, b), exp_jet(0.7 - 1.9, 0.3, scale=-1.0), rtol=1e-14, atol=1e-15)


def test_div_and_recip_of_exponentials():
    a, b = exp_jet(1.3, -0.4, scale=3.0), exp_jet(0.4, -0.4, scale=1.5)
    np.testing.assert_allclose(jets.div(a, b), exp_jet(0.9, -0.4, scale=2.0), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(jets.recip(b), exp_jet(-0.4, -0.4, scale=1 / 1.5), rtol=1e-13, atol=1e-15)


def test_recip_of_one_minus_t_is_the_geometric_series():
    np.testing.assert_allclose(jets.recip(poly_jet([1.0, -1.0])), np.ones(ORDER), rtol=1e-15)


def test_sqrt_of_exponential_and_binomial_series():
    np.testing.assert_allclose(jets.sqrt(exp_jet(1.2, 0.5, scale=4.0)), exp_jet(0.6, 0.5, scale=2.0), rtol=1e-13)
    # sqrt(1 + t) = sum binom(1/2, k) t^k
    binom = [1.0]
    for k in range(1, ORDER):
        binom.append(binom[-1] * (0.5 - (k - 1)) / k)
    np.testing.assert_allclose(jets.sqrt(poly_jet([1.0, 1.0])), binom, rtol=1e-14)


@pytest.mark.parametrize("x0", [-2.5, -0.3, 0.0, 0.8, 4.0])
def test_tanh_of_the_identity_has_the_analytic_derivatives(x0):
    th = math.tanh(x0)
    s = 1.0 - th * th
    expected_derivs = [th, s, -2 * th * s, -2 * s * (1 - 3 * th * th), 8 * th * s * (2 - 3 * th * th)]
    got = jets.derivatives(jets.tanh(poly_jet([x0, 1.0], n=5)))
    np.testing.assert_allclose(got, expected_derivs, rtol=1e-13, atol=1e-15)


def test_tanh_series_at_zero():
    # tanh t = t - t^3/3 + 2 t^5/15 - 17 t^7/315
    got = jets.tanh(poly_jet([0.0, 1.0], n=8))
    np.testing.assert_allclose(got, [0, 1, 0, -1 / 3, 0, 2 / 15, 0, -17 / 315], atol=1e-15)


def test_norm2_and_normalize2_of_a_scaled_rotating_vector():
    # u(t) = exp(c t) (cos w t, sin w t): |u| = exp(c t), u/|u| = (cos w t, sin w t)
    w, c, n = 1.7, 0.4, ORDER
    cos_j = np.array([w**k * math.cos(k * math.pi / 2) / math.factorial(k) for k in range(n)])
    sin_j = np.array([w**k * math.sin(k * math.pi / 2) / math.factorial(k) for k in range(n)])
    e = exp_jet(c, 0.0)
    u = np.array([jets.mul(e, cos_j), jets.mul(e, sin_j)])
    np.testing.assert_allclose(jets.norm2(u), e, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(jets.normalize2(u), [cos_j, sin_j], rtol=1e-12, atol=1e-14)


def test_dot2_scale2_perp2():
    rng = np.random.default_rng(RNG_SEED)
    u, v, s = rng.normal(size=(2, ORDER)), rng.normal(size=(2, ORDER)), rng.normal(size=ORDER)
    np.testing.assert_allclose(jets.dot2(u, v), jets.mul(u[0], v[0]) + jets.mul(u[1], v[1]), rtol=1e-15)
    np.testing.assert_array_equal(jets.perp2(u), np.array([-u[1], u[0]]))  # counter-clockwise, z up
    np.testing.assert_allclose(jets.dot2(jets.perp2(u), u), np.zeros(ORDER), atol=1e-14)
    np.testing.assert_allclose(jets.scale2(s, u), [jets.mul(s, u[0]), jets.mul(s, u[1])], rtol=1e-15)


def test_constant_add_sub():
    np.testing.assert_array_equal(jets.constant(2.5, 4), [2.5, 0.0, 0.0, 0.0])
    a, b = poly_jet([1.0, 2.0, 3.0]), poly_jet([0.5, -1.0])
    np.testing.assert_array_equal(jets.add(a, b), a + b)
    np.testing.assert_array_equal(jets.sub(a, b), a - b)


def test_derivatives_and_from_derivatives_are_inverse():
    rng = np.random.default_rng(RNG_SEED)
    d = rng.normal(size=(2, 6))
    np.testing.assert_allclose(jets.derivatives(jets.from_derivatives(d)), d, rtol=1e-15)
    np.testing.assert_allclose(jets.derivatives(poly_jet([1.0, 2.0, 3.0, 4.0], 4)), [1.0, 2.0, 6.0, 24.0])


# --- random compositions against finite differences ----------------------------------------------


def _compositions():
    """(name, jet function of jets, plain function of floats)."""
    return [
        ("mul", lambda a, b: jets.mul(a, b), lambda a, b: a * b),
        ("div", lambda a, b: jets.div(a, b), lambda a, b: a / b),
        ("recip", lambda a, b: jets.recip(b), lambda a, b: 1.0 / b),
        ("sqrt", lambda a, b: jets.sqrt(b), lambda a, b: math.sqrt(b)),
        ("tanh", lambda a, b: jets.tanh(a), lambda a, b: math.tanh(a)),
        ("tanh(ab/3)/sqrt(b)", lambda a, b: jets.div(jets.tanh(jets.mul(a, b) / 3.0), jets.sqrt(b)),
         lambda a, b: math.tanh(a * b / 3.0) / math.sqrt(b)),
    ]


@pytest.mark.parametrize("name,jet_f,plain_f", _compositions(), ids=[c[0] for c in _compositions()])
def test_operations_match_finite_differences_of_the_plain_function(name, jet_f, plain_f):
    """a(t), b(t) random polynomials (b > 0 near t = 0); the jet's first three derivatives equal
    high-order central differences of the plain formula evaluated along t."""
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    for _ in range(50):
        a = random_jet(rng)
        b = random_jet(rng)
        b[0] = 3.0 + abs(b[0])  # positive on the stencil (|t| <= 0.05)
        got = jets.derivatives(jet_f(a, b))[:4]
        ref = fd_derivatives(lambda t: plain_f(horner(a, t), horner(b, t)), h=0.01)
        err = np.abs(got - ref) / np.maximum(np.abs(ref), 1.0)
        assert err.max() < 1e-6, (name, got, ref)


@pytest.mark.parametrize("op", ["mul", "div", "sqrt", "tanh", "recip", "absolute"])
def test_truncation_does_not_change_the_lower_coefficients(op):
    """Order independence: the first k coefficients of a jet result depend only on the first k of
    its inputs; a length-1 jet is the plain value."""
    rng = np.random.default_rng(7)
    a, b = random_jet(rng), random_jet(rng)
    b[0] = 3.0 + abs(b[0])
    f = {
        "mul": lambda x, y: jets.mul(x, y),
        "div": lambda x, y: jets.div(x, y),
        "sqrt": lambda x, y: jets.sqrt(y),
        "tanh": lambda x, y: jets.tanh(x),
        "recip": lambda x, y: jets.recip(y),
        "absolute": lambda x, y: jets.absolute(x),
    }[op]
    full = f(a, b)
    for k in range(1, ORDER + 1):
        np.testing.assert_allclose(f(a[:k].copy(), b[:k].copy()), full[:k], rtol=1e-15, atol=1e-300)
    plain = {
        "mul": a[0] * b[0],
        "div": a[0] / b[0],
        "sqrt": math.sqrt(b[0]),
        "tanh": math.tanh(a[0]),
        "recip": 1.0 / b[0],
        "absolute": abs(a[0]),
    }[op]
    assert f(a[:1].copy(), b[:1].copy())[0] == pytest.approx(plain, rel=1e-15)


def test_normalize2_order_independence():
    rng = np.random.default_rng(3)
    u = rng.normal(size=(2, ORDER))
    full = jets.normalize2(u)
    for k in range(1, ORDER + 1):
        np.testing.assert_allclose(jets.normalize2(u[:, :k].copy()), full[:, :k], rtol=1e-14, atol=1e-15)
    assert np.hypot(*jets.normalize2(u[:, :1].copy())[:, 0]) == pytest.approx(1.0, abs=1e-15)


# --- |x| and its one-sided jet ---------------------------------------------------------------


def test_sign_is_that_of_the_first_non_zero_coefficient():
    assert jets.sign(poly_jet([-0.2, 5.0])) == -1.0
    assert jets.sign(poly_jet([0.0, 0.0, 3.0])) == 1.0
    assert jets.sign(poly_jet([0.0, -1e-300])) == -1.0
    assert jets.sign(np.zeros(4)) == 0.0


@pytest.mark.parametrize(
    "coeffs",
    [[-0.5, 0.3, 0.1], [0.0, -2.0, 0.4], [0.0, 2.0, -0.4], [0.0, 0.0, -1.0, 0.2], [1.5, -0.2]],
    ids=["negative", "crossing-down", "crossing-up", "touching-from-below", "positive"],
)
def test_absolute_is_the_one_sided_jet_after_the_present_instant(coeffs):
    """|x(t)| for t just after 0 is what the motion is heading to: forward differences of |x| agree
    with the jet even where x crosses zero now."""
    a = poly_jet(coeffs)
    got = jets.derivatives(jets.absolute(a))[:4]
    offsets = np.arange(0, 11)
    h = 0.05  # x keeps its sign on (0, 10 h]; forward differences are exact for these cubics
    values = np.array([abs(horner(a, t)) for t in offsets * h])
    ref = [values[0]] + [fd_weights(offsets, k) @ values / h**k for k in (1, 2, 3)]
    np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-7)
