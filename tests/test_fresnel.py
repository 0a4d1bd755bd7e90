"""Fresnel reflectance: reference values of docs/reflectance.md section 1 (and Mitsuba's habit)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reflectance import fresnel, fresnel_components, fresnel_transmission

D = np.radians


@pytest.mark.parametrize(
    "deg, ext, perp, par, internal",
    [
        # docs/reflectance.md section 1, n = 1.7 (external, then internal at the same angle)
        (0.0, 0.067215, None, None, 0.067215),
        (30.0, 0.069023, 0.092799, 0.045248, 0.111986),
        (36.0, 0.071299, None, None, 0.805881),
        (60.0, 0.120335, None, 3.8e-5, 1.0),
        (80.0, 0.411715, None, None, 1.0),
    ],
)
def test_reference_values_n17(deg, ext, perp, par, internal):
    assert float(fresnel(D(deg), 1.7)) == pytest.approx(ext, abs=1e-6)
    assert float(fresnel(D(deg), 1 / 1.7)) == pytest.approx(internal, abs=1e-6)
    fs, fp = fresnel_components(D(deg), 1.7)
    if perp is not None:
        assert float(fs) == pytest.approx(perp, abs=1e-6)
    if par is not None:
        assert float(fp) == pytest.approx(par, abs=1e-6)


def test_textbook_values():
    # ((n-1)/(n+1))^2 = 0.04 for n = 1.5 at normal incidence (Born & Wolf 1.5.3).
    assert float(fresnel(0.0, 1.5)) == pytest.approx(0.04, abs=1e-15)
    # Normal incidence is the same from both sides.
    assert float(fresnel(0.0, 1 / 1.5)) == pytest.approx(0.04, abs=1e-15)
    # Grazing external incidence reflects everything.
    assert float(fresnel(np.pi / 2, 1.5)) == pytest.approx(1.0, abs=1e-15)
    # n = 1 is no interface at all.
    assert float(fresnel(D(40.0), 1.0)) == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("n", [1.33, 1.5, 1.7, 2.4])
def test_brewster_angle(n):
    fs, fp = fresnel_components(np.arctan(n), n)
    assert abs(float(fp)) < 1e-15
    assert float(fs) > 0.05


def test_total_internal_reflection_is_one_never_nan():
    n = 1 / 1.7
    theta_c = np.arcsin(n)
    assert np.degrees(theta_c) == pytest.approx(36.0319, abs=1e-4)
    theta = np.linspace(0, np.pi / 2, 20001)
    F = fresnel(theta, n)
    fs, fp = fresnel_components(theta, n)
    assert np.all(np.isfinite(F))
    beyond = theta >= theta_c
    assert np.all(F[beyond] == 1.0) and np.all(fs[beyond] == 1.0) and np.all(fp[beyond] == 1.0)
    assert np.all(F[~beyond] < 1.0)
    # Continuity at the critical angle (F approaches 1 like a square root from below).
    assert float(fresnel(theta_c - 1e-10, n)) > 0.999


def test_stokes_reciprocity():
    # F(theta, n) == F(asin(sin(theta) / n), 1/n): exact, see docs/reflectance.md section 1.
    theta = np.linspace(0, np.pi / 2, 1001)
    for n in (1.2, 1.5, 1.7, 2.4):
        inside = np.arcsin(np.sin(theta) / n)
        np.testing.assert_allclose(fresnel(theta, n), fresnel(inside, 1 / n), atol=1e-13)


def test_transmission_is_one_minus_reflectance():
    theta = np.linspace(0, np.pi / 2, 501)
    for n in (1 / 1.7, 1.0, 1.5, 1.7):
        np.testing.assert_allclose(fresnel_transmission(theta, n), 1 - fresnel(theta, n),
                                   atol=1e-14)


def test_broadcasting_and_dtype():
    theta = np.linspace(0, 1.5, 6, dtype=np.float32)
    n = np.array([[1.3], [1.5]])
    F = fresnel(theta, n)
    assert F.shape == (2, 6)
    assert F.dtype == np.float32
    assert fresnel(np.arange(2), 1.5).dtype == np.float64  # integers become float64


def test_numpy_equals_torch():
    theta = np.linspace(0, np.pi / 2, 257)
    for n in (1.7, 1 / 1.7):
        ref = fresnel_components(theta, n)
        got = fresnel_components(torch.tensor(theta), n)
        for r, g in zip(ref, got, strict=True):
            assert isinstance(g, torch.Tensor) and g.dtype == torch.float64
            np.testing.assert_allclose(g.numpy(), r, atol=1e-15)


def test_gradcheck_everywhere_including_tir():
    # Normal incidence, generic angles, grazing, and inside total internal reflection.
    for n in (1.7, 1 / 1.7):
        theta = torch.tensor([1e-4, 0.3, 0.9, 1.2, np.pi / 2 - 1e-4], dtype=torch.float64,
                             requires_grad=True)
        assert torch.autograd.gradcheck(lambda t, n=n: fresnel(t, n), (theta,), eps=1e-7,
                                        atol=1e-6)
    # Gradients are finite exactly at 0, pi/2 and the critical angle.
    for n in (1.7, 1 / 1.7):
        theta = torch.tensor([0.0, np.arcsin(1 / 1.7), np.pi / 2], dtype=torch.float64,
                             requires_grad=True)
        fresnel(theta, n).sum().backward()
        assert torch.all(torch.isfinite(theta.grad))


def test_gradient_wrt_n():
    n = torch.tensor(1.5, dtype=torch.float64, requires_grad=True)
    theta = torch.tensor([0.2, 0.7, 1.3], dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda m: fresnel(theta, m), (n,), eps=1e-7, atol=1e-7)


@pytest.mark.parametrize(
    "theta, n, match",
    [
        (np.nan, 1.5, "theta must be finite"),
        (-0.1, 1.5, r"theta must be an incidence angle in \[0, pi/2\]"),
        (2.0, 1.5, r"theta must be an incidence angle"),
        (0.1, 0.0, r"n \(relative refractive index\) must be > 0"),
        (0.1, np.nan, "n must be finite"),
        ("a", 1.5, "theta must be an array of real numbers"),
    ],
)
def test_bad_input(theta, n, match):
    with pytest.raises(ValueError, match=match):
        fresnel(theta, n)
