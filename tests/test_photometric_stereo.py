"""Photometric stereo on synthetic captures (exact ground truth from datasets_synth)."""

from __future__ import annotations

import numpy as np
import pytest

import datasets_synth as ds
from reflectance import Lambert, OrenNayar, Wolff
from sfs import angular_error, error_summary, photometric_stereo, read_diligent

SPHERE = ds.sphere((40, 40), 17)
LIGHTS = ds.hemisphere(20, max_slant=np.radians(60))


def _mean_err(res, bundle, mask=None):
    m = bundle.mask if mask is None else mask
    return error_summary(res.normals, bundle.normals, m & res.valid)["mean_angular_error_deg"]


def test_lstsq_is_exact_where_every_light_is_lit():
    b = ds.render(SPHERE, Lambert(0.6), LIGHTS, supersample=1)
    res = photometric_stereo(b.images, LIGHTS.directions, b.mask)
    lit = (np.einsum("hwc,kc->khw", b.normals, LIGHTS.directions) > 0).all(0) & b.mask
    assert lit.sum() > 200
    err = angular_error(res.normals, b.normals, lit)
    assert np.nanmax(err) < 1e-5  # degrees; arccos near 1 resolves about 1e-6
    np.testing.assert_allclose(res.albedo[lit], 0.6, atol=1e-12)
    assert np.nanmax(res.residual[lit]) < 1e-12
    assert res.success and res.method == "lstsq" and res.valid[b.mask].all()


def test_robust_rejects_shadows():
    lights = ds.hemisphere(30, max_slant=np.radians(80))
    b = ds.render(SPHERE, Lambert(0.6), lights, supersample=1)
    ls = photometric_stereo(b.images, lights.directions, b.mask, method="lstsq")
    rb = photometric_stereo(b.images, lights.directions, b.mask, method="robust")
    assert _mean_err(ls, b) > 1.0
    assert _mean_err(rb, b) < 1e-6
    # Its inliers are the lit lights.
    lit = np.einsum("hwc,kc->khw", b.normals, lights.directions) > 1e-9
    m = b.mask & rb.valid
    assert np.mean(rb.inliers[:, m] == lit[:, m]) > 0.99
    l1 = photometric_stereo(b.images, lights.directions, b.mask, method="l1")
    assert _mean_err(l1, b) < _mean_err(ls, b)


def test_light_order_does_not_matter(rng):
    b = ds.render(SPHERE, Lambert(), LIGHTS, supersample=1)
    perm = rng.permutation(len(LIGHTS))
    for method in ("lstsq", "robust", "l1"):
        a = photometric_stereo(b.images, LIGHTS.directions, b.mask, method=method)
        p = photometric_stereo(b.images[perm], LIGHTS.directions[perm], b.mask, method=method)
        np.testing.assert_allclose(a.normals, p.normals, atol=1e-9)


def test_colour_integer_and_intensities():
    inten = np.linspace(0.5, 2.0, len(LIGHTS))[:, None] * [1.0, 0.8, 0.6]
    lights = ds.DirectionalLights(LIGHTS.directions, inten)
    b = ds.render(SPHERE, Lambert(0.5), lights, supersample=1)  # (K, H, W, 3)
    res = photometric_stereo(b.images, LIGHTS.directions, b.mask, intensities=inten,
                             method="robust")
    assert res.albedo.shape == (40, 40, 3)
    assert _mean_err(res, b) < 1e-6
    np.testing.assert_allclose(res.albedo[b.mask & res.valid], 0.5, atol=1e-9)
    # 16-bit integers: scaled to [0, 1]; normals are scale-free.
    q = np.round(b.images / b.images.max() * 65535).astype(np.uint16)
    r16 = photometric_stereo(q, LIGHTS.directions, b.mask, intensities=inten, method="robust")
    assert _mean_err(r16, b) < 0.05


@pytest.mark.parametrize("model", [Wolff(n=1.5, p=0.95), OrenNayar(sigma=0.3)])
def test_model_based_recovers_what_lambert_cannot(model):
    b = ds.render(SPHERE, model, LIGHTS, supersample=1)
    lam = photometric_stereo(b.images, LIGHTS.directions, b.mask, method="robust")
    mb = photometric_stereo(b.images, LIGHTS.directions, b.mask, model=model)
    assert mb.method == "model"
    assert _mean_err(lam, b) > 1.0
    assert _mean_err(mb, b) < 1e-3
    expect = model.rho if isinstance(model, Wolff) else model.albedo
    np.testing.assert_allclose(np.median(mb.albedo[mb.valid]), expect, rtol=1e-6)
    assert mb.history[-1] < mb.history[0]


def test_model_based_fits_shared_material_parameters():
    b = ds.render(SPHERE, OrenNayar(sigma=0.4), LIGHTS, supersample=1)
    res = photometric_stereo(b.images, LIGHTS.directions, b.mask, model=OrenNayar(sigma=0.1),
                             fit=("sigma",))
    assert res.params["sigma"] == pytest.approx(0.4, abs=2e-3)
    assert res.model["sigma"] == pytest.approx(0.4, abs=2e-3)
    assert _mean_err(res, b) < 0.05


def test_callback_can_stop_the_solver():
    b = ds.render(SPHERE, Wolff(), LIGHTS, supersample=1)
    seen = []

    def cb(r):
        seen.append((r.iteration, r.method))
        if r.iteration == 2:
            raise StopIteration

    res = photometric_stereo(b.images, LIGHTS.directions, b.mask, model=Wolff(), callback=cb)
    assert seen == [(1, "model"), (2, "model")]
    assert not res.success and "stopped by the callback" in res.message


def test_the_old_two_argument_callback_still_works_and_warns():
    b = ds.render(SPHERE, Wolff(), LIGHTS, supersample=1)
    seen = []

    def cb(it, cost):
        seen.append(it)
        if it == 1:
            raise StopIteration

    with pytest.warns(DeprecationWarning, match="callback"):
        photometric_stereo(b.images, LIGHTS.directions, b.mask, model=Wolff(), callback=cb)
    assert seen == [0, 1]


def test_degenerate_pixels_are_flagged_not_nan():
    b = ds.render(SPHERE, Lambert(), LIGHTS, supersample=1)
    imgs = b.images.copy()
    imgs[:, 20, 20] = 0.0  # a black pixel
    res = photometric_stereo(imgs, LIGHTS.directions, b.mask, method="robust")
    assert not res.valid[20, 20] and np.all(res.normals[20, 20] == 0)
    assert np.all(np.isfinite(res.normals)) and np.all(np.isfinite(res.albedo))
    assert "degenerate" in res.message


def test_reads_what_the_renderer_exports(tmp_path):
    inten = np.linspace(0.5, 2.0, len(LIGHTS))
    b = ds.render(SPHERE, Lambert(0.7), ds.DirectionalLights(LIGHTS.directions, inten),
                  supersample=1)
    folder = ds.export_diligent(b, tmp_path / "s")
    cap = read_diligent(folder, color="gray")
    assert cap.images.shape == (len(LIGHTS), 40, 40) and cap.normals is not None
    np.testing.assert_allclose(cap.images, b.images / inten[:, None, None], atol=2e-5)
    res = photometric_stereo(cap.images, cap.light_directions, cap.mask, method="robust")
    assert error_summary(res.normals, cap.normals, cap.mask)["mean_angular_error_deg"] < 0.05


@pytest.mark.parametrize("kwargs, match", [
    (dict(images=np.ones((2, 4, 4))), "at least 3 images"),
    (dict(images=np.ones((4, 4))), r"images must have shape \(K, H, W\)"),
    (dict(lights=np.ones((3, 3))), "lights must span 3-D"),
    (dict(lights=[[0, 0, 1.0]] * 4), "lights must have shape"),
    (dict(lights=[[0, 0, 1.0], [0, 0, 0], [1, 0, 1]]), "lights must be non-zero"),
    (dict(mask=np.zeros((5, 5), bool)), "mask is empty"),
    (dict(mask=np.ones((4, 5), bool)), "mask must have shape"),
    (dict(images=np.full((3, 5, 5), np.nan)), "images must be finite inside the mask"),
    (dict(method="magic"), "method must be one of"),
    (dict(intensities=[1.0, 2.0]), "intensities must have shape"),
    (dict(intensities=[1.0, 0.0, 1.0]), "intensities must be finite and > 0"),
    (dict(fit=("sigma",)), "fit= needs method='model'"),
    (dict(method="model", model=Wolff(), fit=("sigma",)), "has no parameter 'sigma'"),
])
def test_bad_input(kwargs, match):
    args = dict(images=np.ones((3, 5, 5)), lights=np.eye(3) + 0.1, mask=None)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        photometric_stereo(args.pop("images"), args.pop("lights"), args.pop("mask"), **args)


def test_angular_error_and_summary():
    t = np.zeros((2, 2, 3))
    t[..., 2] = 1
    e = t.copy()
    e[0, 0] = [np.sin(0.1), 0, np.cos(0.1)]
    e[1, 1] = 0  # no estimate: NaN, not counted
    err = angular_error(e, t)
    assert err[0, 0] == pytest.approx(np.degrees(0.1)) and np.isnan(err[1, 1])
    s = error_summary(e, t, np.array([[True, True], [False, True]]))
    assert s["pixels"] == 2 and s["mean_angular_error_deg"] == pytest.approx(np.degrees(0.1) / 2)
    assert float(angular_error([0, 0, 1.0], [0, 0, 1.0 + 1e-17])) == 0.0  # clipped, no NaN
    with pytest.raises(ValueError, match="same shape"):
        angular_error(np.ones((2, 3)), np.ones((3, 3)))
    with pytest.raises(ValueError, match="no pixel to compare"):
        error_summary(t, t, np.zeros((2, 2), bool))


def test_read_folder_plain_layout(tmp_path):
    import cv2

    from sfs import read_folder

    b = ds.render(SPHERE, Lambert(0.7), LIGHTS, supersample=1)
    scale = 255 / b.images.max()
    for k, im in enumerate(b.images):
        cv2.imwrite(str(tmp_path / f"img_{k:02d}.png"), np.round(im * scale).astype(np.uint8))
    np.savetxt(tmp_path / "lights.txt", LIGHTS.directions)
    cv2.imwrite(str(tmp_path / "mask.png"), b.mask.astype(np.uint8) * 255)
    cap = read_folder(tmp_path, linearize="none")
    assert cap.images.shape == (len(LIGHTS), 40, 40) and np.array_equal(cap.mask, b.mask)
    res = photometric_stereo(cap.images, cap.light_directions, cap.mask, method="robust")
    assert error_summary(res.normals, b.normals, b.mask & res.valid)[
        "mean_angular_error_deg"] < 1.0  # 8-bit images
    with pytest.raises(ValueError, match="no light file"):
        (tmp_path / "lights.txt").unlink()
        read_folder(tmp_path)
    with pytest.raises(ValueError, match="does not exist"):
        read_folder(tmp_path / "nope")


def test_three_images_are_enough_for_every_method():
    lights = ds.DirectionalLights([[0.3, 0.2, 1.0], [-0.3, 0.25, 1.0], [0.05, -0.35, 1.0]])
    b = ds.render(ds.sphere((24, 24), 8), OrenNayar(sigma=0.3, variant="qualitative"), lights,
                  supersample=1)
    lit = (np.einsum("hwc,kc->khw", b.normals, lights.directions) > 0).all(0) & b.mask
    for method, model in (("lstsq", "lambert"), ("robust", "lambert"), ("l1", "lambert"),
                          ("model", OrenNayar(sigma=0.3, variant="qualitative"))):
        res = photometric_stereo(b.images, lights.directions, b.mask, model=model,
                                 method=method)
        assert res.valid[lit].all(), method
    assert _mean_err(res, b, lit) < 1e-3


def test_lstsq_zero_outside_the_mask_even_with_nan_there():
    b = ds.render(SPHERE, Lambert(), LIGHTS, supersample=1)
    imgs = b.images.copy()
    mask = np.ones((40, 40), bool)
    mask[:, :4] = False
    imgs[:, :, :4] = np.nan
    res = photometric_stereo(imgs, LIGHTS.directions, mask, method="lstsq")
    assert np.all(res.normals[~mask] == 0) and np.all(res.albedo[~mask] == 0)


def _corrupted_wolff(fraction=0.15, seed=3):
    lights = ds.hemisphere(24, max_slant=np.radians(60))
    b = ds.render(ds.sphere((32, 32), 12), Wolff(), lights, supersample=1)
    rng = np.random.default_rng(seed)
    imgs = b.images.copy()
    lit = imgs > 0.05 * imgs.max()
    bad = lit & (rng.random(imgs.shape) < fraction)
    dark = rng.random(imgs.shape) < 0.5
    imgs[bad & dark] = 0.0  # cast shadows
    imgs[bad & ~dark] *= 3.0  # highlights the diffuse model does not describe
    return b, lights, imgs, bad


def test_the_robust_model_fit_rejects_shadows_and_highlights():
    b, lights, imgs, bad = _corrupted_wolff()
    plain = photometric_stereo(imgs, lights.directions, b.mask, model=Wolff(), robust=False)
    robust = photometric_stereo(imgs, lights.directions, b.mask, model=Wolff())
    e_plain, e_robust = _mean_err(plain, b, b.mask), _mean_err(robust, b, b.mask)
    assert e_robust < 0.1 and e_plain > 10 * e_robust
    m = b.mask
    # the corrupted observations are rejected, the others kept where they are not dark (a
    # tenth of the pixel's 90th-percentile brightness: possible shadows, left out by design)
    assert (~robust.inliers[:, m][bad[:, m]]).mean() > 0.95
    clean = ~bad[:, m]
    dark = imgs[:, m] <= 0.1 * np.quantile(imgs[:, m], 0.9, axis=0)
    assert robust.inliers[:, m][clean & ~dark].mean() > 0.97
    assert not robust.inliers[:, m][clean & dark & (imgs[:, m] > 0)].any()
    assert plain.inliers[:, m].all()


def test_robust_needs_redundancy_and_a_boolean():
    lights = ds.DirectionalLights([[0.3, 0.2, 1.0], [-0.3, 0.25, 1.0], [0.05, -0.35, 1.0]])
    b = ds.render(ds.sphere((24, 24), 8), Wolff(), lights, supersample=1)
    one = photometric_stereo(b.images, lights.directions, b.mask, model=Wolff())
    two = photometric_stereo(b.images, lights.directions, b.mask, model=Wolff(), robust=False)
    np.testing.assert_allclose(one.normals, two.normals, atol=1e-9)  # 3 lights: no rejection
    with pytest.raises(ValueError, match="robust"):
        photometric_stereo(b.images, lights.directions, b.mask, model=Wolff(), robust="yes")


def test_a_fitted_parameter_at_its_bound_is_reported_not_a_result():
    b = ds.render(SPHERE, Lambert(), LIGHTS, supersample=1)  # Oren-Nayar's sigma = 0 here
    with pytest.warns(RuntimeWarning, match="sigma .* bound"):
        res = photometric_stereo(b.images, LIGHTS.directions, b.mask,
                                 model=OrenNayar(sigma=0.2), fit=("sigma",))
    assert res.at_bound == ("sigma",) and "bound" in res.message


def test_fit_refuses_wolffs_p_where_it_only_scales_and_obeys_max_iter(monkeypatch):
    b = ds.render(SPHERE, Wolff(), LIGHTS, supersample=1)
    for mode in ("constant", "shape"):
        with pytest.raises(ValueError, match="'p' cannot be estimated"):
            photometric_stereo(b.images, LIGHTS.directions, b.mask, model=Wolff(mode=mode),
                               fit=("p",))
    import sfs._ps_model as psm

    seen = {}
    real = psm.minimize_scalar

    def spy(*args, **kwargs):
        seen.update(kwargs["options"])
        return real(*args, **kwargs)

    monkeypatch.setattr(psm, "minimize_scalar", spy)
    photometric_stereo(b.images, LIGHTS.directions, b.mask, model=Wolff(), fit=("n",),
                       max_iter=7)
    assert seen["maxiter"] == 7
