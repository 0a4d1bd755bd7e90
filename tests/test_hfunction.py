"""Chandrasekhar's H-function: identities and checks of docs/reflectance.md sections 2 and 8."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.integrate import quad

from reflectance import h_function
from reflectance.hfunction import approx_nodes

P_VALUES = (0.05, 0.5, 0.9, 0.95, 1.0)


def _h_form_a(mu: float, p: float) -> float:
    """Representation (A) by adaptive QUADPACK, independent of the library's form-B code.

    ln H(mu) = -(mu/pi) int_0^{pi/2} ln(1 - p t cot t) / (cos^2 t + mu^2 sin^2 t) dt
    (Chandrasekhar 1950, eq. V.86; docs/reflectance.md 2.2 A). The kernel peaks at pi/2 with
    width ~mu: a breakpoint there.
    """
    if mu == 0:
        return 1.0

    def one_minus_tcot(t):
        if t < 1e-3:
            t2 = t * t
            return t2 / 3 + t2 * t2 / 45 + 2 * t2**3 / 945
        return 1 - t / np.tan(t)

    def f(t):
        return np.log((1 - p) + p * one_minus_tcot(t)) / (np.cos(t) ** 2 + mu**2 * np.sin(t) ** 2)

    pts = [max(np.pi / 2 - 10 * mu, 1e-6), max(np.pi / 2 - mu, 1e-6)]
    val = quad(f, 0, np.pi / 2, points=pts, limit=400, epsabs=1e-13, epsrel=1e-12)[0]
    return float(np.exp(-mu / np.pi * val))


def _integrate(f, n=48):
    """int_0^1 f(mu) dmu with dyadic Gauss panels toward 0 (H has mu log mu there)."""
    x, w = np.polynomial.legendre.leggauss(n)
    total = 0.0
    for j in range(50):
        a, b = 2.0 ** -(j + 1), 2.0**-j
        total += (w * (b - a) / 2) @ f(a + (b - a) * (x + 1) / 2)
    return total


@pytest.mark.parametrize("p", P_VALUES)
def test_exact_matches_independent_form_a(p):
    mu = np.array([0.0, 1e-6, 1e-5, 0.003, 0.05, 0.2, 0.5, 0.77, 0.999, 1.0])
    ref = np.array([_h_form_a(m, p) for m in mu])
    np.testing.assert_allclose(h_function(mu, p), ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(h_function(mu, p, method="quadrature"), ref, rtol=0, atol=1e-10)


def test_exact_is_accurate_to_1e_10_everywhere():
    rng = np.random.default_rng(1)
    mu = np.concatenate([rng.random(300), 10.0 ** rng.uniform(-15, 0, 300), [0.0, 1.0]])
    for p in (0.3, 1.0):
        ref = h_function(mu, p, method="quadrature")
        assert np.max(np.abs(h_function(mu, p) - ref)) < 1e-10


def test_published_value_conservative():
    # H(1) = 2.90781 for conservative isotropic scattering (Chandrasekhar 1950, Table XIII).
    assert float(h_function(1.0, 1.0)) == pytest.approx(2.90781, abs=1e-5)
    assert float(h_function(0.0, 0.7)) == 1.0


@pytest.mark.parametrize("p", P_VALUES)
def test_nonlinear_equation_holds(p):
    # 1/H(mu) = sqrt(1 - p) + (p/2) int_0^1 mu' H(mu') / (mu + mu') dmu'   (section 2.1)
    for mu in (0.05, 0.3, 0.7, 1.0):
        rhs = np.sqrt(1 - p) + p / 2 * _integrate(lambda x, mu=mu: x * h_function(x, p) / (mu + x))
        assert 1 / float(h_function(mu, p)) == pytest.approx(rhs, abs=1e-12)


@pytest.mark.parametrize("p", P_VALUES)
def test_zeroth_moment(p):
    # alpha_0 = int_0^1 H dmu = (2/p)(1 - sqrt(1 - p))
    a0 = _integrate(lambda x: h_function(x, p))
    assert a0 == pytest.approx(2 / p * (1 - np.sqrt(1 - p)), abs=1e-12)


def test_conservative_moments_and_hopf_constant():
    a1 = _integrate(lambda x: x * h_function(x, 1.0))
    a2 = _integrate(lambda x: x * x * h_function(x, 1.0))
    assert a1 == pytest.approx(2 / np.sqrt(3), abs=1e-11)
    assert a2 / a1 == pytest.approx(0.7104460896, abs=1e-10)  # Hopf's q(inf)


def test_approx_first_order_closed_form():
    mu = np.linspace(0, 1, 11)
    for p in P_VALUES:
        expect = (1 + np.sqrt(3) * mu) / (1 + np.sqrt(3 * (1 - p)) * mu)
        np.testing.assert_allclose(h_function(mu, p, method="approx", order=1), expect,
                                   atol=1e-15)


@pytest.mark.parametrize("order", [1, 2, 4, 8, 16])
@pytest.mark.parametrize("p", [0.5, 0.95, 1.0])
def test_approx_solves_the_discrete_equation(order, p):
    # H_N satisfies the Gauss-discretised equation exactly: H(mu) = 1 + (p/2) mu H(mu)
    # sum_j a_j H(mu_j) / (mu + mu_j), a_j the positive-half weights of the 2N-point rule.
    x, w = np.polynomial.legendre.leggauss(2 * order)
    mu_j, a_j = x[x > 0], w[x > 0]
    assert a_j.sum() == pytest.approx(1.0, abs=1e-14)
    hj = h_function(mu_j, p, method="approx", order=order)
    for mu in (0.0, 0.1, 0.5, 1.0):
        h = float(h_function(mu, p, method="approx", order=order))
        rhs = 1 + p / 2 * mu * h * np.sum(a_j * hj / (mu + mu_j))
        assert h == pytest.approx(rhs, abs=1e-13)


def test_approx_error_falls_with_order_like_the_note():
    mu = np.array([0.1, 0.5, 1.0])
    exact = h_function(mu, 1.0)
    errs = {n: np.abs(h_function(mu, 1.0, method="approx", order=n) - exact) for n in (4, 8, 64)}
    # docs/reflectance.md 2.3: N=4: 0.019/0.013/0.0099; N=8: 0.0072/0.0033/0.0024;
    # N=64: 1.6e-4/5e-5/3.7e-5
    np.testing.assert_allclose(errs[4], [0.019, 0.013, 0.0099], rtol=0.05)
    np.testing.assert_allclose(errs[8], [0.0072, 0.0033, 0.0024], rtol=0.05)
    np.testing.assert_allclose(errs[64], [1.6e-4, 5e-5, 3.7e-5], rtol=0.05)
    assert np.all(errs[64] < errs[8]) and np.all(errs[8] < errs[4])


def test_approx_roots_bracketed_by_poles():
    mu, k = approx_nodes(6, 0.9)
    s = k**2
    poles = np.sort(1 / mu**2)
    assert 0 < s[0] < poles[0]
    assert np.all((s[1:] > poles[:-1]) & (s[1:] < poles[1:]))


def test_torch_matches_numpy_and_is_differentiable():
    mu = np.concatenate([np.linspace(0, 1, 101), [1e-7, 3e-3]])
    for p in (0.6, 1.0):
        ref = h_function(mu, p)
        got = h_function(torch.tensor(mu), p)
        assert got.dtype == torch.float64
        np.testing.assert_allclose(got.numpy(), ref, atol=1e-15)
        got32 = h_function(torch.tensor(mu, dtype=torch.float32), p)
        assert got32.dtype == torch.float32
        np.testing.assert_allclose(got32.numpy(), ref, atol=1e-5)
    x = torch.tensor([0.01, 0.2, 0.55, 0.93, 1.0 - 1e-6], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: h_function(t, 0.9), (x,), eps=1e-7, atol=1e-7)
    xa = torch.tensor([0.1, 0.6], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: h_function(t, 0.9, method="approx", order=3),
                                    (xa,), eps=1e-7, atol=1e-7)


def test_float32_numpy_kept():
    assert h_function(np.linspace(0, 1, 5, dtype=np.float32), 0.9).dtype == np.float32


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(mu=0.5, p=0.0), r"p must be in \(0, 1\]"),
        (dict(mu=0.5, p=1.2), r"p must be in \(0, 1\]"),
        (dict(mu=0.5, p=np.nan), "p must be finite"),
        (dict(mu=1.5, p=0.5), r"mu must be a direction cosine in \[0, 1\]"),
        (dict(mu=np.nan, p=0.5), "mu must be finite"),
        (dict(mu=0.5, p=0.5, method="bogus"), "method must be one of"),
        (dict(mu=0.5, p=0.5, method="approx"), "order must be a positive integer"),
        (dict(mu=0.5, p=0.5, method="approx", order=0), "order must be a positive integer"),
    ],
)
def test_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        h_function(**kwargs)


def test_order_ignored_warns():
    with pytest.warns(RuntimeWarning, match="order is ignored"):
        h_function(0.5, 0.5, order=3)
