"""Photometric stereo on real data: the DiLiGenT ball's 96 photographs, and DiLiGenT's
ground-truth normal maps rendered with non-Lambertian models (issue 4's targets)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REALDATA, data_dir

import datasets_synth as ds
from reflectance import OrenNayar, Wolff
from sfs import error_summary, photometric_stereo, read_diligent

DATA = data_dir()
pytestmark = REALDATA


@pytest.fixture(scope="module")
def ball():
    return read_diligent(DATA / "diligent_native" / "ballPNG", color="gray")


def _mean(res, truth, mask):
    return error_summary(res.normals, truth, mask)["mean_angular_error_deg"]


def test_reader_on_the_real_layout(ball):
    assert ball.images.shape == (96, 512, 612) and ball.mask.sum() == 15791
    assert ball.normals.shape == (512, 612, 3)
    np.testing.assert_allclose(np.linalg.norm(ball.normals[ball.mask], axis=1), 1, atol=1e-6)
    assert ball.light_intensities.shape == (96, 3)


def test_ball_least_squares_reproduces_diligent_l2(ball):
    # DiLiGenT's own L2 baseline for the ball: 4.10 degrees (Shi et al. 2016, Table 2); the
    # shipped estNormalNonLambert/ballPNG_Normal_l2.mat gives 4.096 against Normal_gt.
    res = photometric_stereo(ball.images, ball.light_directions, ball.mask, method="lstsq")
    assert abs(_mean(res, ball.normals, ball.mask) - 4.10) <= 0.3


def test_ball_robust_beats_two_point_two_degrees(ball):
    res = photometric_stereo(ball.images, ball.light_directions, ball.mask, method="robust")
    assert _mean(res, ball.normals, ball.mask) <= 2.2
    l1 = photometric_stereo(ball.images, ball.light_directions, ball.mask, method="l1")
    assert _mean(l1, ball.normals, ball.mask) < 3.0


def test_the_robust_wolff_fit_beats_robust_lambert_on_the_real_ball(ball):
    # issue 14: fitting every observation, Wolff lost to robust Lambert on the mean (2.75 vs
    # 1.94 deg at full resolution); Tukey-weighted IRLS from the robust inliers wins (1.61)
    m = np.zeros_like(ball.mask)
    m[::3, ::3] = ball.mask[::3, ::3]  # every 9th pixel, for the test's time
    lam = photometric_stereo(ball.images, ball.light_directions, m, method="robust")
    wolff = photometric_stereo(ball.images, ball.light_directions, m, model=Wolff(n=1.5))
    plain = photometric_stereo(ball.images, ball.light_directions, m, model=Wolff(n=1.5),
                               robust=False)
    e_lam, e_w, e_plain = (_mean(r, ball.normals, m) for r in (lam, wolff, plain))
    assert e_w < e_lam - 0.2 and e_w < e_plain - 0.8
    assert wolff.inliers[:, m].mean() < 0.99 and plain.inliers[:, m].all()


@pytest.mark.parametrize("model", [Wolff(n=1.5, p=0.95), OrenNayar(sigma=0.3)])
def test_model_based_on_diligent_shapes(model):
    d = np.load(DATA / "diligent_normals" / "cat.npz")
    every = ds.read_lights(DATA / "diligent_native" / "ballPNG")
    n = d["normal"][::4, ::4].astype(np.float64)  # every 16th pixel, for the test's time
    m = d["mask"][::4, ::4] > 0
    scene = ds.from_normals(n, m)
    b = ds.render(scene, model, every.directions)
    lam = photometric_stereo(b.images, every.directions, m, method="lstsq")
    assert 1.5 <= _mean(lam, n, m) <= 4.5  # Lambert is off by a few degrees
    res = photometric_stereo(b.images, every.directions, m, model=model)
    assert _mean(res, n, m & res.valid) <= 0.5
    assert res.valid[m].mean() > 0.99
    noisy = ds.render(scene, model, every.directions, noise=0.01, rng=0)
    rn = photometric_stereo(noisy.images, every.directions, m, model=model)
    assert _mean(rn, n, m & rn.valid) <= 1.5


@pytest.mark.slow
def test_wolff_ggx_with_fitted_n_and_roughness_on_the_real_ball(ball):
    # issue 14: per-pixel diffuse and specular weights, n and roughness fitted, DiLiGenT's K
    from reflectance import WolffGGX

    K = np.load(DATA / "diligent_normals" / "cat.npz")["K"]  # DiLiGenT's one camera
    m = np.zeros_like(ball.mask)
    m[::4, ::4] = ball.mask[::4, ::4]  # every 16th pixel, for the test's time
    lam = photometric_stereo(ball.images, ball.light_directions, m, method="robust")
    res = photometric_stereo(ball.images, ball.light_directions, m, K=K,
                             model=WolffGGX(n=1.5, roughness=0.3), fit=("n", "roughness"))
    e_lam = error_summary(lam.normals, ball.normals, m)
    e = error_summary(res.normals, ball.normals, m)
    assert e["mean_angular_error_deg"] < e_lam["mean_angular_error_deg"] - 0.3
    assert e["median_angular_error_deg"] < e_lam["median_angular_error_deg"] - 0.5
    assert set(res.params) == {"n", "roughness"} and res.at_bound == ()
    assert np.nanmin(res.specular[res.valid]) >= 0 and res.valid[m].mean() > 0.99


@pytest.mark.slow
def test_the_real_capture_settings_meet_the_issue_target_on_the_real_ball(ball):
    # issue 14's target (mean <= 1.2, median <= 1.0 deg) with sfs.bench.ps.real_model_options:
    # Wolff + GGX, n and roughness fitted, each image's ambient offset estimated, K
    from sfs.bench.ps import real_model_options

    K = np.load(DATA / "diligent_normals" / "cat.npz")["K"]
    m = np.zeros_like(ball.mask)
    m[::4, ::4] = ball.mask[::4, ::4]  # every 16th pixel (full resolution: 1.106 / 0.926)
    res = photometric_stereo(ball.images, ball.light_directions, m, **real_model_options(K))
    e = error_summary(res.normals, ball.normals, m)
    assert e["mean_angular_error_deg"] <= 1.2 and e["median_angular_error_deg"] <= 1.0
    # the room's light: a positive offset in every image, about 1% of a pixel facing its light
    assert (res.ambient > 0).all() and 0.0005 < np.median(res.ambient) < 0.004
    assert "ambient offsets estimated" in res.message and res.at_bound == ()
