"""Model-based photometric stereo with a specular lobe (per-pixel diffuse and specular weights by
variable projection) and perspective views (issue 14)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.optimize import nnls

import datasets_synth as ds
from reflectance import GGX, Dichromatic, OrenNayar, Wolff, WolffGGX
from sfs import photometric_stereo
from sfs._ps_specular import nnls2, pixel_views

SPHERE = ds.sphere((36, 36), 15)
LIGHTS = ds.hemisphere(24, max_slant=np.radians(55))


def _angles(res, truth, where):
    cos = np.clip(np.sum(res.normals * truth, axis=-1), -1, 1)
    return np.degrees(np.arccos(cos))[where]


def _maps(shape):
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    a = 0.5 + 0.4 * np.sin(xx / 5.0) * np.cos(yy / 7.0)
    b = 0.2 + 0.15 * np.cos(xx / 4.0 + yy / 9.0)
    return a, b


@pytest.fixture(scope="module")
def varying():
    """A sphere whose diffuse albedo and specular weight vary per pixel (two renders combined:
    pixel centres only, so the per-pixel sum is exact)."""
    d = ds.render(SPHERE, Wolff(n=1.5, mode="shape"), LIGHTS, supersample=1)
    g = ds.render(SPHERE, GGX(roughness=0.3, n=1.5), LIGHTS, supersample=1)
    a, b = _maps(SPHERE.shape)
    return d, a * d.images + b * g.images, a, b


def test_nnls2_matches_scipy(rng):
    m, k = 40, 12
    Rd, Rs = rng.random((m, k)), rng.random((m, k)) ** 3
    It = rng.normal(size=(m, k)) * 0.3 + 0.5 * Rd + 0.2 * Rs
    W = rng.random((m, k))
    a, b = (x.numpy() for x in nnls2(*(torch.as_tensor(v) for v in (Rd, Rs, It, W))))
    for i in range(m):
        w = np.sqrt(W[i])
        ref, _ = nnls(np.stack([Rd[i], Rs[i]], 1) * w[:, None], It[i] * w)
        np.testing.assert_allclose([a[i], b[i]], ref, atol=1e-10)
    assert (a >= 0).all() and (b >= 0).all()


def test_per_pixel_albedo_and_specular_weight_are_recovered(varying):
    d, images, a, b = varying
    res = photometric_stereo(images, LIGHTS.directions, d.mask, model=WolffGGX(roughness=0.3))
    v = res.valid
    assert v[d.mask].mean() > 0.98  # rim pixels lit by too few lights are flagged
    assert _angles(res, d.normals, v).max() <= 0.01
    np.testing.assert_allclose(res.albedo[v], a[v], atol=1e-6)  # constant mode: albedo is rho
    np.testing.assert_allclose(res.specular[v], b[v], atol=1e-6)
    assert np.isnan(res.specular[~v]).all() and res.specular.shape == d.mask.shape
    assert res.residual_rms < 1e-9  # the residual uses both per-pixel weights


def test_dichromatic_sum_gets_the_same_per_pixel_weights(varying):
    # the parts' own albedos are free per-pixel weights: the maps are the per-pixel albedos
    d, images, a, b = varying
    both = Dichromatic(Wolff(n=1.5, mode="shape"), GGX(roughness=0.3, albedo=0.5))
    res = photometric_stereo(images, LIGHTS.directions, d.mask, model=both, robust=False)
    v = res.valid
    assert _angles(res, d.normals, v).max() <= 0.01
    np.testing.assert_allclose(res.specular[v], b[v], atol=1e-6)
    np.testing.assert_allclose(res.albedo[v], a[v], atol=1e-6)


def test_diffuse_models_have_no_specular_map():
    b = ds.render(SPHERE, Wolff(n=1.5), LIGHTS, supersample=1)
    res = photometric_stereo(b.images, LIGHTS.directions, b.mask, model=Wolff(n=1.5))
    assert res.specular is None
    lam = photometric_stereo(b.images, LIGHTS.directions, b.mask, method="robust")
    assert lam.specular is None


def test_pixel_views_follow_the_library_frame():
    K = np.array([[50.0, 0, 10.0], [0, 50.0, 5.0], [0, 0, 1]])
    m = np.zeros((12, 24), bool)
    m[5, 10] = m[5, 20] = m[0, 10] = True  # centre, right of it, above it
    v = pixel_views(K, m)  # row-major: (0, 10), (5, 10), (5, 20)
    np.testing.assert_allclose(v[1], [0, 0, 1], atol=1e-15)
    # a point right of the axis sees the camera to its left; a point above sees it below
    np.testing.assert_allclose(v[2], np.array([-10.0, 0, 50]) / np.hypot(10, 50), atol=1e-15)
    np.testing.assert_allclose(v[0], np.array([0, -5.0, 50]) / np.hypot(5, 50), atol=1e-15)


def test_perspective_views_are_used_with_K():
    # Oren-Nayar couples view and light (Wolff's view factor is a per-pixel scale)
    K = np.array([[45.0, 0, 17.5], [0, 45.0, 17.0], [0, 0, 1]])
    model = OrenNayar(sigma=0.4)
    b = ds.render(SPHERE, model, LIGHTS, camera=K, supersample=1)
    with_k = photometric_stereo(b.images, LIGHTS.directions, b.mask, model=model, K=K)
    ortho = photometric_stereo(b.images, LIGHTS.directions, b.mask, model=model)
    v = with_k.valid & ortho.valid
    assert v[b.mask].mean() > 0.98
    assert _angles(with_k, b.normals, v).max() <= 0.01
    assert np.median(_angles(ortho, b.normals, v)) > 0.1  # measurably worse without K
    assert with_k.residual_rms < 1e-9 < ortho.residual_rms


def test_perspective_specular_model():
    K = np.array([[45.0, 0, 17.5], [0, 45.0, 17.0], [0, 0, 1]])
    model = WolffGGX(roughness=0.3, specular=0.5)
    b = ds.render(SPHERE, model, LIGHTS, camera=K, supersample=1)
    res = photometric_stereo(b.images, LIGHTS.directions, b.mask, model=model, K=K,
                             robust=False)
    ortho = photometric_stereo(b.images, LIGHTS.directions, b.mask, model=model, robust=False)
    v = res.valid & ortho.valid
    assert v[b.mask].mean() > 0.98
    assert _angles(res, b.normals, v).max() <= 0.01
    assert np.median(_angles(ortho, b.normals, v)) > 0.02
    np.testing.assert_allclose(res.specular[v], 0.5, atol=1e-6)


def test_K_is_ignored_by_lambert_and_checked():
    b = ds.render(SPHERE, "lambert", LIGHTS, supersample=1)
    K = np.array([[45.0, 0, 17.5], [0, 45.0, 17.0], [0, 0, 1]])
    for kw in (dict(method="robust"), dict(method="lstsq"), dict(method="model")):
        with pytest.warns(RuntimeWarning, match="ignores K"):
            photometric_stereo(b.images, LIGHTS.directions, b.mask, K=K, **kw)
    with pytest.raises(ValueError, match="K"):
        photometric_stereo(b.images, LIGHTS.directions, b.mask, model=Wolff(), K=np.eye(2))


@pytest.mark.parametrize("fit", [("sigma",), ("roughness", "bogus")])
def test_fit_names_are_checked(fit, varying):
    d, images, *_ = varying
    with pytest.raises(ValueError, match="fit"):
        photometric_stereo(images, LIGHTS.directions, d.mask, model=WolffGGX(), fit=fit)
    with pytest.raises(ValueError, match="fit"):
        photometric_stereo(images, LIGHTS.directions, d.mask, model=Wolff(), fit=("roughness",))


@pytest.mark.slow
def test_roughness_and_n_are_fitted_by_variable_projection():
    truth = WolffGGX(n=1.6, roughness=0.25, specular=0.8)
    b = ds.render(SPHERE, truth, LIGHTS, supersample=1)
    m = b.mask & (np.add.outer(np.arange(36), np.arange(36)) % 3 == 0)  # a third, for time
    res = photometric_stereo(b.images, LIGHTS.directions, m,
                             model=WolffGGX(n=1.4, roughness=0.4), fit=("n", "roughness"))
    assert res.params["roughness"] == pytest.approx(0.25, abs=2e-3)
    assert res.params["n"] == pytest.approx(1.6, abs=1e-2)  # two coordinate sweeps
    assert res.model["roughness"] == res.params["roughness"] and res.at_bound == ()
    assert np.median(_angles(res, b.normals, res.valid)) <= 0.01


@pytest.mark.slow
def test_a_roughness_at_its_bound_is_reported():
    # a lobe wider than the search range: the fit runs to the upper bound and says so
    sky = ds.hemisphere(12, max_slant=np.radians(50))
    small = ds.sphere((20, 20), 8)
    b = ds.render(small, GGX(roughness=1.0, n=1.5), sky, supersample=1)
    wide = b.images + 0.2 * ds.render(small, Wolff(mode="shape"), sky, supersample=1).images
    with pytest.warns(RuntimeWarning, match="roughness"):
        res = photometric_stereo(wide, sky.directions, b.mask, model=WolffGGX(),
                                 fit=("roughness",))
    assert res.at_bound == ("roughness",) and "roughness" in res.message


@pytest.mark.parametrize("kw, name", [(dict(roughness=-0.1), "roughness"),
                                      (dict(roughness=float("nan")), "roughness"),
                                      (dict(specular=-0.5), "specular")])
def test_bad_specular_parameters_name_themselves(kw, name):
    with pytest.raises(ValueError, match=name):
        WolffGGX(**kw)


def test_dark_observations_are_left_out_of_the_pixels_but_not_of_the_profiles(monkeypatch):
    """Dim observations (grazing light) are where n and the roughness show: the fit= profiles
    keep them, while the per-pixel rounds leave out the dark ones (possible shadows)."""
    from sfs import _ps_specular

    b = ds.render(SPHERE, WolffGGX(roughness=0.3, specular=0.5), LIGHTS, supersample=1)
    seen = []
    solve = _ps_specular.SpecularProblem.solve

    def spy(self, n, s, It, *, max_iter, W=None, **kw):
        seen.append((max_iter, It.numpy().copy(), None if W is None else W.numpy().copy()))
        return solve(self, n, s, It, max_iter=max_iter, W=W, **kw)

    monkeypatch.setattr(_ps_specular.SpecularProblem, "solve", spy)
    photometric_stereo(b.images, LIGHTS.directions, b.mask, model=WolffGGX(roughness=0.3),
                       fit=("roughness",), max_iter=40)
    profiles = [w[(I > 0) & (I <= 0.1 * np.quantile(I, 0.9, axis=1, keepdims=True))]
                for it, I, w in seen if it == 15]
    pixels = [w[(I > 0) & (I <= 0.1 * np.quantile(I, 0.9, axis=1, keepdims=True))]
              for it, I, w in seen if it == 40 and len(I) == b.mask.sum()]  # not restarts
    assert profiles and pixels
    assert all(p.size > 20 and (p > 0).mean() > 0.5 for p in profiles)
    assert all(p.size > 20 and not (p > 0).any() for p in pixels)


def test_restarts_rescue_pixels_that_explain_a_cast_shadow_by_their_horizon(monkeypatch):
    """Peaks with cast shadows: pixels whose lights are a third shadowed can settle where the
    normal puts the shadowed lights at its horizon; their residual scale is far above the
    image's, and restarts from tilted normals find the right minimum (1.4% -> 0.3% of the
    pixels off by more than 10 deg, measured)."""
    from sfs import _ps_model
    from sfs.metrics import angular_error

    lights = ds.hemisphere(60, max_slant=np.radians(50)).directions
    truth = WolffGGX(n=1.5, roughness=0.2, specular=0.3)
    b = ds.render(ds.peaks((64, 64), amplitude=6.0), truth, lights, shadows="cast",
                  noise=0.01, rng=0)

    def far_off():
        res = photometric_stereo(b.images, lights, b.mask, model=truth)
        err = angular_error(res.normals, b.normals, b.mask)[b.mask]
        return np.mean(err > 10), np.nanmean(err)

    with_restarts = far_off()
    monkeypatch.setattr(_ps_model, "_RESTART_SCALE", float("inf"))
    without = far_off()
    assert without[0] > 0.01 and with_restarts[0] < 0.005
    assert with_restarts[1] < 0.7 < without[1]
