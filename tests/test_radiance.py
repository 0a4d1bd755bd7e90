"""The shared interface: model.radiance shapes, broadcasting, dtypes, torch, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import random_normals

from reflectance import (
    Lambert,
    OrenNayar,
    ReflectanceMap,
    ShapeError,
    Wolff,
    WolffOrenNayar,
    check_normals,
    gradients_to_normals,
    normals_to_gradients,
)
from reflectance._base import ReflectanceModel

MODELS = [
    Lambert(0.8),
    Wolff(n=1.7, p=0.95),
    Wolff(n=1.5, p=0.9, mode="shape"),
    Wolff(n=1.5, p=0.9, mode="geometric"),
    OrenNayar(0.7, 0.4),
    OrenNayar(0.7, 0.4, "qualitative"),
    WolffOrenNayar(0.7, 1.6, 0.3),
]
IDS = [repr(m) for m in MODELS]


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _reference_radiance(model, n, light, view, e=1.0):
    """Radiance from explicit local angles: phi from tangent-plane projections."""
    ci = np.sum(n * light, -1)
    cr = np.sum(n * view, -1)
    lt = light - ci[..., None] * n
    vt = view - cr[..., None] * n
    den = np.linalg.norm(lt, axis=-1) * np.linalg.norm(vt, axis=-1)
    cp = np.where(den > 1e-9, np.sum(lt * vt, -1) / np.where(den > 1e-9, den, 1), 1.0)
    f = model.brdf(ci, cr, np.clip(cp, -1, 1))
    return e * f * np.maximum(ci, 0)


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_radiance_equals_brdf_times_cos_general_view(model, rng):
    n = random_normals(rng, (40, 30))
    light = _unit([0.4, -0.3, 0.8])
    view = _unit(rng.normal(size=(40, 30, 3)) * 0.3 + [0, 0, 1])
    got = model.radiance(n, light, view, irradiance=2.5)
    np.testing.assert_allclose(got, _reference_radiance(model, n, light, view, 2.5),
                               atol=1e-12)


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_fast_paths_equal_the_generic_path(model, rng):
    # Lambert and Wolff override _radiance with fused kernels: they must equal the base path.
    n = random_normals(rng, (64, 48))
    lights = _unit(rng.normal(size=(5, 3)) * 0.5 + [0, 0, 1])
    e = rng.uniform(0.5, 2, 5)
    views = [(0.0, 0.0, 1.0), _unit([0.2, -0.1, 1.0]),
             _unit(rng.normal(size=(64, 48, 3)) * 0.2 + [0, 0, 1])]
    for dtype, tol in ((np.float64, 1e-13), (np.float32, 2e-6)):
        nd = n.astype(dtype)
        for view in views:
            for lgt, ek in ((lights, e), (lights[2], e[2])):
                g = model._prepare(nd, lgt, view, ek)
                fast = model._radiance(g)
                generic = ReflectanceModel._radiance(model, g)
                assert fast.dtype == dtype and generic.dtype == dtype
                assert fast.shape == generic.shape
                np.testing.assert_allclose(fast, generic, atol=tol * float(np.max(generic)))


def test_lambert_cos_over_pi_and_attached_shadow():
    n = np.vstack([_unit([[0, 0, 1], [1, 0, 1], [-1, 0, 0.2], [0, 1, -0.5]]), np.zeros((1, 3))])
    got = Lambert().radiance(n, [1, 0, 1])  # light normalised here
    l = _unit([1, 0, 1])
    expect = np.maximum(n @ l, 0) / np.pi
    expect[3] = 0  # faces away from the viewer
    np.testing.assert_allclose(got, expect, atol=1e-15)
    assert got[4] == 0  # zero normals (masked background) give 0


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_shapes_and_broadcasting(model, rng):
    n = random_normals(rng, (2, 7, 5))
    lights = _unit(rng.normal(size=(4, 3)) + [0, 0, 2])
    assert model.radiance(n, lights[0]).shape == (2, 7, 5)
    many = model.radiance(n, lights, irradiance=np.arange(1.0, 5.0))
    assert many.shape == (4, 2, 7, 5)
    for k in range(4):
        np.testing.assert_allclose(many[k], model.radiance(n, lights[k], irradiance=k + 1.0),
                                   atol=1e-14)
    view = _unit(rng.normal(size=(7, 5, 3)) * 0.2 + [0, 0, 1])  # broadcasts against (2, 7, 5, 3)
    per_pixel = model.radiance(n, lights, view)
    assert per_pixel.shape == (4, 2, 7, 5)
    np.testing.assert_allclose(per_pixel[1, 0], model.radiance(n[0], lights[1], view), atol=1e-14)
    assert model.radiance(n[0, 0, 0], lights[0]).shape == ()


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_dtypes(model, rng):
    n = random_normals(rng, (6, 6))
    assert model.radiance(n.astype(np.float32), [0, 0, 1]).dtype == np.float32
    assert model.radiance(n, np.array([0, 0, 1], np.float32)).dtype == np.float64
    assert model.radiance(np.array([[0, 0, 1]]), [0, 0, 1]).dtype == np.float64  # ints


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_numpy_equals_torch(model, rng):
    n = random_normals(rng, (16, 12))
    lights = _unit(rng.normal(size=(3, 3)) + [0, 0, 1.5])
    view = _unit(rng.normal(size=(16, 12, 3)) * 0.2 + [0, 0, 1])
    ref = model.radiance(n, lights, view, irradiance=[1.0, 2.0, 0.5])
    got = model.radiance(torch.tensor(n), lights, view, irradiance=[1.0, 2.0, 0.5])
    assert isinstance(got, torch.Tensor) and got.dtype == torch.float64
    np.testing.assert_allclose(got.numpy(), ref, atol=1e-13)
    got32 = model.radiance(torch.tensor(n, dtype=torch.float32), lights)
    assert got32.dtype == torch.float32
    np.testing.assert_allclose(got32.numpy(), model.radiance(n, lights), atol=1e-5)
    # Tensors elsewhere pull numpy normals to torch.
    got_l = model.radiance(n, torch.tensor(lights))
    assert isinstance(got_l, torch.Tensor)


def _normal(theta, phi=0.3):
    return [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_gradcheck_float64_including_normal_and_grazing(model):
    # Generic geometry: gradcheck with respect to the normals, the light and the irradiance.
    n = torch.tensor([_normal(0.3), _normal(0.9, 2.0), _normal(1.2, -1.0)], dtype=torch.float64,
                     requires_grad=True)
    light = torch.tensor(_unit([0.3, 0.2, 0.9]), requires_grad=True)
    e = torch.tensor(1.3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b, c: model.radiance(a, b, irradiance=c),
                                    (n, light, e), eps=1e-7, atol=1e-6)
    # Gradients are finite at normal incidence/viewing and at grazing angles.
    for normal, lgt in ((_normal(0.0), [0, 0, 1]), (_normal(0.0), _normal(0.5)),
                        (_normal(0.5), _normal(0.5)), (_normal(np.pi / 2 - 1e-9), [0, 0, 1]),
                        (_normal(0.4), _normal(np.pi / 2, 2.0)), (_normal(1e-8), [0, 0, 1])):
        nt = torch.tensor([normal], dtype=torch.float64, requires_grad=True)
        lt = torch.tensor(lgt, dtype=torch.float64, requires_grad=True)
        model.radiance(nt, lt).sum().backward()
        assert torch.all(torch.isfinite(nt.grad)) and torch.all(torch.isfinite(lt.grad))


def test_reflectance_map_matches_radiance(rng):
    p, q = rng.normal(size=(2, 20, 20))
    for model in MODELS:
        R = ReflectanceMap(model, [0.2, 0.3, 1.0])
        np.testing.assert_allclose(R(p, q), model.radiance(gradients_to_normals(p, q),
                                                           [0.2, 0.3, 1.0]), atol=1e-15)
    R = Lambert().reflectance_map([0, 0, 1])
    assert float(R(0.0, 0.0)) == pytest.approx(1 / np.pi)
    # R(p, q) = (1 + p ps + q qs) / sqrt(1 + p^2 + q^2) / sqrt(1 + ps^2 + qs^2) / pi, with the
    # light (-ps, -qs, 1) (Horn 1977): checks the gradient signs of the conventions.
    ps, qs = 0.4, -0.7
    R = Lambert().reflectance_map([-ps, -qs, 1.0])
    pp, qq = 0.3, 0.5
    horn = (1 + pp * ps + qq * qs) / np.sqrt(1 + pp**2 + qq**2) / np.sqrt(1 + ps**2 + qs**2)
    assert float(R(pp, qq)) == pytest.approx(horn / np.pi, rel=1e-14)
    pt = torch.tensor([0.1, -0.4], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a: R(a, a * 0.5), (pt,), eps=1e-7, atol=1e-7)


def test_gradients_normals_round_trip(rng):
    n = random_normals(rng, (30, 30), min_z=0.05)
    p, q = normals_to_gradients(n)
    np.testing.assert_allclose(gradients_to_normals(p, q), n, atol=1e-14)
    # A plane z = a x + b y has p = a, q = b and normal (-a, -b, 1)/norm.
    np.testing.assert_allclose(gradients_to_normals(2.0, -1.0), _unit([-2.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="n_z > 0"):
        normals_to_gradients([0.0, 1.0, 0.0])


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(normals=np.ones((4, 2)), light=[0, 0, 1]), ShapeError, r"normals must have shape"),
        (dict(normals=np.full((2, 3), np.nan), light=[0, 0, 1]), ValueError, "normals must be"),
        (dict(normals=np.ones((5, 3)), light=[0, 0, 1]), ValueError, "normals must be unit"),
        (dict(normals=np.zeros((0, 3)), light=[0, 0, 1]), ShapeError, "must not be empty"),
        (dict(normals=[0, 0, 1.0], light=[0, 0, 0]), ValueError, "light must be non-zero"),
        (dict(normals=[0, 0, 1.0], light=[np.nan, 0, 1]), ValueError, "light must be finite"),
        (dict(normals=[0, 0, 1.0], light=[0, 1]), ShapeError, r"light must have shape"),
        (dict(normals=[0, 0, 1.0], light=np.ones((2, 2, 3))), ShapeError, "light must have"),
        (dict(normals=[0, 0, 1.0], light=[0, 0, 1], view=[0, 0]), ShapeError, "view must"),
        (dict(normals=np.ones((4, 3)) / np.sqrt(3), light=[0, 0, 1], view=np.ones((3, 3))),
         ShapeError, "view must have shape"),
        (dict(normals=np.ones((4, 3)) / np.sqrt(3), light=[0, 0, 1], view=np.ones((2, 4, 3))),
         ShapeError, "view must have shape"),
        (dict(normals=[0, 0, 1.0], light=[0, 0, 1], irradiance=-1.0), ValueError,
         "irradiance must be >= 0"),
        (dict(normals=[0, 0, 1.0], light=np.eye(3), irradiance=[1.0, 2.0]), ShapeError,
         "irradiance must be a scalar or have shape"),
        (dict(normals=[0, 0, 1.0], light=[0, 0, 1], irradiance=np.nan), ValueError,
         "irradiance must be finite"),
    ],
)
def test_bad_input(kwargs, exc, match):
    for model in (Lambert(), Wolff(), OrenNayar(sigma=0.2)):
        with pytest.raises(exc, match=match):
            model.radiance(**kwargs)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_normal_anywhere_is_caught(rng, bad):
    n = random_normals(rng, (100, 100))
    n[17, 33] = [bad, 0.0, 1.0]  # not in the sampled subset of the unit check
    for model in MODELS:
        with pytest.raises(ValueError, match="normals must be finite"):
            model.radiance(n, [0.3, 0, 1])
        with pytest.raises(ValueError, match="normals must be finite"):
            model.radiance(torch.tensor(n), [0.3, 0, 1])


def test_large_irradiance_float32_is_not_mistaken_for_nan(rng):
    n = random_normals(rng, (100, 100)).astype(np.float32)
    out = Lambert().radiance(n, [0, 0, 1], irradiance=1e36)
    assert out.dtype == np.float32 and np.isfinite(out).all()


def test_mixed_backends_keep_the_normals_dtype(rng):
    n = random_normals(rng, (5, 4))
    e = torch.tensor([1.0, 2.0], dtype=torch.float32, requires_grad=True)
    lights = np.array([[0, 0, 1.0], [0.3, 0, 1]])
    out = Wolff().radiance(n, lights, irradiance=e)
    assert out.dtype == torch.float64
    np.testing.assert_allclose(out.detach().numpy(), Wolff().radiance(n, lights, irradiance=[1, 2]),
                               atol=1e-15)
    out.sum().backward()
    assert torch.isfinite(e.grad).all()
    out32 = Wolff().radiance(n, torch.tensor(lights, dtype=torch.float32))
    assert out32.dtype == torch.float64


def test_check_normals():
    check_normals(np.array([[0, 0, 1.0], [0, 0, 0]]))
    with pytest.raises(ValueError, match="contains zero vectors"):
        check_normals(np.array([[0, 0, 0.0]]), allow_zero=False)
    with pytest.raises(ValueError, match=r"normals must be unit vectors.*1 are not"):
        check_normals(np.array([[0, 0, 1.0], [0, 0, 2.0]]))


def test_brdf_bad_input():
    with pytest.raises(ValueError, match=r"cos_i must be a cosine in \[-1, 1\]"):
        Lambert().brdf(1.5, 0.5)
    with pytest.raises(ValueError, match="cos_phi must be finite"):
        OrenNayar().brdf(0.5, 0.5, np.nan)


def test_local_cosines_match_radiance(rng):
    from reflectance import local_cosines

    n = random_normals(rng, (20, 20))
    light = _unit(rng.normal(size=(20, 20, 3)) * 0.3 + [0.2, 0, 1])  # per-pixel directions
    view = _unit([0.1, 0.2, 1.0])
    ci, cr, cp = local_cosines(n, light, view)
    ct = local_cosines(n, torch.tensor(light), view)  # a tensor anywhere gives torch
    np.testing.assert_allclose(ct[2].numpy(), cp, atol=1e-15)
    for model in MODELS:
        got = model.brdf(ci, cr, cp) * np.maximum(ci, 0)
        np.testing.assert_allclose(got, _reference_radiance(model, n, light, view), atol=1e-13)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu(rng):
    n = random_normals(rng, (64, 64))
    lights = _unit(rng.normal(size=(4, 3)) + [0, 0, 1.5])
    for model in MODELS:
        cpu = model.radiance(torch.tensor(n), lights)
        gpu = model.radiance(torch.tensor(n, device="cuda"), lights)
        assert gpu.device.type == "cuda"
        np.testing.assert_allclose(gpu.cpu().numpy(), cpu.numpy(), atol=1e-12)
