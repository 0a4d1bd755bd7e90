"""The model-based solver's Jacobians (forward differences over pixel blocks) against forward-mode
automatic differentiation, the blocks against one whole evaluation, and the convergence tests
that stop the Levenberg-Marquardt at the data's rounding floor (issue 14's speed)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
import torch.autograd.forward_ad as fwAD

import datasets_synth as ds
import sfs._ps_jacobian as jac
from reflectance import OrenNayar, Wolff, WolffGGX
from sfs import photometric_stereo
from sfs._ps_model import _Problem, _QuadraticProblem
from sfs._ps_specular import SpecularProblem, split_specular

LIGHTS = ds.hemisphere(40, max_slant=np.radians(60)).directions


def _normals(m, seed=0):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(m, 3))
    n[:, 2] = np.abs(n[:, 2]) + 0.6
    return torch.as_tensor(n / np.linalg.norm(n, axis=1, keepdims=True))


def _forward_mode(fn, n, t, *arrays):
    """The reference: one dual pass of ``fn`` along ``t``."""
    with warnings.catch_warnings(), fwAD.dual_level():
        warnings.simplefilter("ignore", DeprecationWarning)
        eps = fwAD.make_dual(torch.zeros(n.shape[0], dtype=n.dtype),
                             torch.ones(n.shape[0], dtype=n.dtype))
        nd = n + eps[:, None] * t
        return fwAD.unpack_dual(fn(nd / nd.norm(dim=1, keepdim=True), *arrays)).tangent


def _away_from_kinks(n, L, v=(0.0, 0.0, 1.0), margin=0.02):
    """(M, K): observations whose light and view cosines are clear of 0 (the attached-shadow
    and horizon kinks, where a one-sided difference and the dual pass pick different sides)."""
    ci = n @ torch.as_tensor(L).T
    cr = n @ torch.as_tensor(v, dtype=n.dtype)
    return (ci.abs() > margin) & (cr[:, None] > margin)


@pytest.mark.parametrize("model", [Wolff(n=1.5, mode="shape"), OrenNayar(sigma=0.3),
                                   OrenNayar(sigma=0.3, variant="qualitative")],
                         ids=["wolff", "oren-nayar-full", "oren-nayar-qualitative"])
def test_differences_match_forward_mode(model):
    n = _normals(500)
    prob = (_QuadraticProblem if model.name == "oren-nayar" and model.variant == "full"
            else _Problem)(model, LIGHTS, torch.float64, torch.device("cpu"))
    t1, t2 = jac.tangent_basis(n)
    got = jac.tangent_derivatives(prob._radiance, len(LIGHTS), n, (t1, t2), None)
    ok = _away_from_kinks(n, LIGHTS)
    for t, d in zip((t1, t2), got, strict=True):
        ref = _forward_mode(prob._radiance, n, t, None)
        err = (d - ref).abs()
        if err.dim() == 3:  # the quadratic problem's (X, Y) parts
            err = err.amax(-1)
        scale = ref.abs().amax()
        assert float(err[ok].max()) <= 1e-6 * float(scale)
        assert torch.isfinite(d).all()


def test_projected_specular_differences_match_forward_mode():
    n = _normals(300, seed=1)
    d, s = split_specular(WolffGGX(roughness=0.3, specular=0.5))
    prob = SpecularProblem(d, s, LIGHTS, torch.float64, torch.device("cpu"))
    Rd, Rs = prob.bases(n)
    It = 0.6 * Rd + 0.3 * Rs + 0.01 * torch.as_tensor(
        np.random.default_rng(2).normal(size=Rd.shape))
    W = torch.ones_like(It)
    t1, _ = jac.tangent_basis(n)
    (got,) = jac.tangent_derivatives(prob._projected, len(LIGHTS), n, (t1,), It, W, None)
    ref = _forward_mode(prob._projected, n, t1, It, W, None)
    ok = _away_from_kinks(n, LIGHTS)
    assert float((got - ref).abs()[ok].max()) <= 1e-5 * float(ref.abs().amax())


def test_blocks_cover_the_pixels_once_and_match_one_evaluation(monkeypatch):
    assert jac.blocks(0, 10) == []
    sl = jac.blocks(1000, 96)
    covered = np.concatenate([np.arange(1000)[s] for s in sl])
    np.testing.assert_array_equal(covered, np.arange(1000))
    monkeypatch.setattr(jac, "_BLOCK_ELEMENTS", 40 * 64)  # 64-pixel blocks with 40 lights
    n = _normals(300)
    prob = _Problem(Wolff(n=1.5), LIGHTS, torch.float64, torch.device("cpu"))
    assert len(jac.blocks(300, len(LIGHTS))) == 5
    whole = prob._radiance(n, None)
    np.testing.assert_allclose(prob.radiance(n).numpy(), whole.numpy(), rtol=1e-14, atol=0)
    views = torch.as_tensor(np.tile([0.05, -0.02, 1.0], (300, 1)) / np.sqrt(1.0029))
    np.testing.assert_allclose(prob.radiance(n, views).numpy(), prob._radiance(n, views).numpy(),
                               rtol=1e-14, atol=0)


def test_noise_free_fit_stops_at_the_rounding_floor():
    """Normals stored in float32 (as DiLiGenT's ground truth is) render images the model fits
    only to about 1e-9: the cost stops at that floor within a few steps, where every further
    step is rejected; those must not run lambda up to its cap (47 iterations before, 14 now)."""
    sphere = ds.sphere((40, 40), 17)
    b0 = ds.render(sphere, Wolff(n=1.5), LIGHTS, supersample=1)
    n32 = b0.normals.astype(np.float32).astype(np.float64)
    b = ds.render(ds.from_normals(n32, b0.mask), Wolff(n=1.5), LIGHTS)
    truth = n32[b.mask] / np.linalg.norm(n32[b.mask], axis=1, keepdims=True)
    n0 = truth + 0.03
    n0 /= np.linalg.norm(n0, axis=1, keepdims=True)
    prob = _Problem(Wolff(n=1.5, mode="shape"), LIGHTS, torch.float64, torch.device("cpu"))
    It = torch.as_tensor(b.images[:, b.mask].T)
    nan = torch.full((It.shape[0],), float("nan"), dtype=torch.float64)
    n, s, _, cost = prob.solve(torch.as_tensor(n0), nan, It, max_iter=100)
    assert prob.iterations <= 20
    err = np.degrees(np.arccos(np.clip((n.numpy() * truth).sum(1), -1, 1)))
    lit = (b.images[:, b.mask] > 0).sum(0) >= 4
    assert err[lit].max() <= 1e-4


def test_model_fit_is_unchanged_by_the_block_size(monkeypatch):
    sphere = ds.sphere((30, 30), 12)
    b = ds.render(sphere, Wolff(n=1.5), LIGHTS, supersample=1)
    rng = np.random.default_rng(3)
    images = b.images + 0.005 * rng.normal(size=b.images.shape)
    ref = photometric_stereo(images, LIGHTS, b.mask, model=Wolff(n=1.5))
    monkeypatch.setattr(jac, "_BLOCK_ELEMENTS", 40 * 64)
    got = photometric_stereo(images, LIGHTS, b.mask, model=Wolff(n=1.5))
    # Equal to the convergence tolerance (the block matrix products round differently).
    np.testing.assert_allclose(got.normals, ref.normals, atol=1e-7)
    np.testing.assert_allclose(got.albedo, ref.albedo, rtol=1e-7)
