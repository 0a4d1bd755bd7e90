"""Per-image ambient offsets in photometric stereo (``ambient="estimate"``): read where the
fitted normals put pixels in attached shadow, subtracted, the images solved again."""

from __future__ import annotations

import json

import numpy as np
import pytest

import datasets_synth as ds
from reflectance import Wolff, WolffGGX
from sfs import photometric_stereo
from sfs._ps_ambient import _MIN_PIXELS, estimate_ambient
from sfs.cli import main

SPHERE = ds.sphere((40, 40), 17)
# Every light slanted enough that some of the sphere is in its attached shadow.
RINGS = np.concatenate([ds.ring(8, np.radians(40)).directions,
                        ds.ring(8, np.radians(60), azimuth=np.pi / 8).directions])


def _angles(res, truth, where):
    cos = np.clip(np.sum(res.normals * truth, axis=-1), -1, 1)
    return np.degrees(np.arccos(cos))[where]


def _offsets(k, scale, seed=0):
    return scale * np.random.default_rng(seed).uniform(0.01, 0.03, k)


@pytest.mark.parametrize("model", [Wolff(n=1.5), WolffGGX(roughness=0.3, specular=0.3)])
def test_offsets_are_read_exactly_from_attached_shadows(model):
    d = ds.render(SPHERE, model, RINGS, supersample=1)  # pixel centres: exact zeros in shadow
    c = _offsets(len(RINGS), d.images.max())
    shifted = d.images + c[:, None, None]
    plain = photometric_stereo(shifted, RINGS, d.mask, model=model)
    res = photometric_stereo(shifted, RINGS, d.mask, model=model, ambient="estimate")
    # A rendered attached shadow is exactly 0: what the image reads there is the offset.
    np.testing.assert_allclose(res.ambient, c, rtol=0, atol=1e-12)
    assert "all 16 images" in res.message and res.success
    ok = res.valid & d.mask
    assert ok[d.mask].mean() > 0.97
    assert _angles(res, d.normals, ok).max() <= 0.01
    assert _angles(plain, d.normals, plain.valid).mean() > 0.5  # the offset bends the normals


def test_images_without_shadowed_pixels_get_the_others_median():
    lights = ds.hemisphere(24, max_slant=np.radians(55))  # the frontal ones shadow nothing
    d = ds.render(SPHERE, Wolff(n=1.5), lights, supersample=1)
    c = _offsets(24, d.images.max(), seed=1)
    res = photometric_stereo(d.images + c[:, None, None], lights, d.mask, model=Wolff(n=1.5),
                             ambient="estimate")
    known = np.isclose(res.ambient, c, rtol=0, atol=1e-12)  # read from their shadows
    assert 0 < known.sum() < 24 and f"{known.sum()} of 24 images" in res.message
    assert not known[np.argsort(lights.directions[:, 2])[-3:]].any()  # the frontal ones
    np.testing.assert_allclose(res.ambient[~known], np.median(c[known]), atol=1e-12)


def test_no_offset_is_estimated_as_noise_level():
    d = ds.render(SPHERE, Wolff(n=1.5), RINGS, noise=0.01, rng=3)
    plain = photometric_stereo(d.images, RINGS, d.mask, model=Wolff(n=1.5))
    res = photometric_stereo(d.images, RINGS, d.mask, model=Wolff(n=1.5), ambient="estimate")
    # The middle-half mean of zero-mean noise over some 20-100 shadowed pixels per image
    # (sigma 1% of the maximum): well below the 1-3% offsets of the tests above.
    assert np.abs(res.ambient).max() <= 0.008 * d.images.max()
    ok = res.valid & plain.valid
    assert abs(_angles(res, d.normals, ok).mean() - _angles(plain, d.normals, ok).mean()) < 0.05


def test_colour_offsets_and_lambert_methods():
    d = ds.render(SPHERE, "lambert", RINGS, supersample=1)
    tint = np.array([1.0, 0.8, 0.6])
    c = _offsets(len(RINGS), d.images.max())[:, None] * tint
    rgb = d.images[..., None] * tint + c[:, None, None, :]
    res = photometric_stereo(rgb, RINGS, d.mask, method="robust", ambient="estimate")
    assert res.ambient.shape == (len(RINGS), 3)
    np.testing.assert_allclose(res.ambient, c, atol=1e-12)
    assert np.median(_angles(res, d.normals, res.valid)) <= 0.01


def test_no_attached_shadow_warns_and_leaves_the_images():
    d = ds.render(SPHERE, Wolff(n=1.5), RINGS, supersample=1)
    centre = d.mask & (d.normals[..., 2] > 0.95)  # no light is 95 deg from these normals
    with pytest.warns(RuntimeWarning, match="attached shadow"):
        res = photometric_stereo(d.images, RINGS, centre, model=Wolff(n=1.5),
                                 ambient="estimate")
    assert not res.ambient.any() and "ambient not estimated" in res.message


def test_estimate_ambient_needs_enough_pixels_inside_the_edge():
    L = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])  # the first light is behind every pixel
    # 7 x 7 keeps 25 pixels 1 px in from the edge (>= 20); 4 x 4 is too sparse for an edge
    # (its erosion would keep 4 of 16) and has 16 in all
    for side, known_want in [(4, 0), (7, 1)]:
        imgs = np.full((2, side, side), 0.25)
        imgs[:, 0] = 0.0  # an edge row (the background a rim pixel mixes in): not read
        n = np.broadcast_to([0.0, 0.0, 1.0], (side, side, 3))
        ones = np.ones((side, side), bool)
        c, known = estimate_ambient(imgs, ones, n, ones, L)
        assert known == known_want and _MIN_PIXELS == 20
        # the second light shadows nothing: it gets the first one's offset, or all are 0
        np.testing.assert_array_equal(c, [0.25 * known_want] * 2)


def test_a_sparse_mask_is_read_too():
    d = ds.render(SPHERE, Wolff(n=1.5), RINGS, supersample=1)
    c = _offsets(len(RINGS), d.images.max())
    m = np.zeros_like(d.mask)
    m[::2, ::2] = d.mask[::2, ::2]  # every 4th pixel: all of them on an erosion's edge
    res = photometric_stereo(d.images + c[:, None, None], RINGS, m, model=Wolff(n=1.5),
                             ambient="estimate")
    known = np.isclose(res.ambient, c, rtol=0, atol=1e-12)  # read, and exact
    assert known.sum() >= 8 and f"{known.sum()} of 16 images" in res.message


def test_the_middle_half_mean_resolves_offsets_below_an_8bit_step():
    rng = np.random.default_rng(4)
    side = 40
    true = 0.4 / 255  # below one 8-bit step; the sensor's noise dithers it
    imgs = np.round((true + rng.normal(0, 1 / 255, (1, side, side))) * 255).clip(0) / 255
    n = np.broadcast_to([0.0, 0.0, 1.0], (side, side, 3))
    ones = np.ones((side, side), bool)
    c, _ = estimate_ambient(imgs, ones, n, ones, np.array([[0.0, 0.0, -1.0]]))
    assert np.median(imgs) in (0.0, 1 / 255)  # the median is stuck to a step
    assert abs(c[0] - true) < 0.25 / 255


def test_a_stopped_fit_reads_no_offset():
    d = ds.render(SPHERE, Wolff(n=1.5), RINGS, supersample=1)

    def stop(r):
        raise StopIteration

    res = photometric_stereo(d.images + 0.01, RINGS, d.mask, model=Wolff(n=1.5),
                             ambient="estimate", callback=stop)
    assert not res.success and not res.ambient.any()
    assert "the first fit did not succeed" in res.message


def test_integer_images_given_intensities_and_the_default_method():
    lights = ds.ring(12, np.radians(60))  # wide shadows even for lstsq's biased normals
    d = ds.render(SPHERE, "lambert", lights, supersample=1)
    e = np.linspace(0.6, 1.4, len(lights))
    offset = 9 / 65535
    raw = np.round((d.images * e[:, None, None] / d.images.max() * 0.8 + offset)
                   * 65535).astype(np.uint16)
    res = photometric_stereo(raw, lights, d.mask, intensities=e, ambient="estimate")
    assert res.method == "lstsq" and res.timings["total"] >= res.timings["ambient"] > 0
    # in the units of the images after the intensities: 16-bit scaled to 1, divided by e
    # (exact to the 16-bit step where read; lstsq's bent normals leave a few to the median)
    read = np.isclose(res.ambient, offset / e, rtol=0, atol=1e-6)
    assert read.sum() >= 9 and f"{read.sum()} of 12 images" in res.message


def test_warnings_of_the_inner_fits_reach_the_caller_once(recwarn):
    d = ds.render(SPHERE, Wolff(n=1.5), RINGS, supersample=1)
    photometric_stereo(d.images, RINGS, d.mask, model=Wolff(n=1.5), ambient="estimate",
                       K=np.array([[80.0, 0, 19.5], [0, 80.0, 19.5], [0, 0, 1]]),
                       method="robust")  # K is ignored by robust: one warning, not three
    got = [w for w in recwarn if "K" in str(w.message)]
    assert len(got) == 1 and got[0].filename == __file__


@pytest.mark.slow  # the real-capture settings on a small render (about 30 s)
def test_the_real_capture_settings_on_a_render_with_offsets():
    from sfs.bench.ps import real_model_options

    K = np.array([[400.0, 0, 23.5], [0, 400.0, 23.5], [0, 0, 1]])
    truth = WolffGGX(n=1.5, roughness=0.3, specular=0.3)
    scene = ds.sphere((48, 48), 20)
    d = ds.render(scene, truth, RINGS, camera=K, noise=0.005, rng=2)
    c = _offsets(len(RINGS), d.images.max())
    res = photometric_stereo(d.images + c[:, None, None], RINGS, d.mask,
                             **real_model_options(K))
    assert np.abs(res.ambient - c).max() < 0.5 * 0.005 * d.images.max()  # half the noise's sd
    assert np.median(_angles(res, d.normals, res.valid & d.mask)) < 0.5


@pytest.mark.parametrize("bad", ["yes", 0.01, True])
def test_bad_ambient_names_itself(bad):
    d = ds.render(SPHERE, "lambert", RINGS, supersample=1)
    with pytest.raises(ValueError, match="ambient"):
        photometric_stereo(d.images, RINGS, d.mask, ambient=bad)


def test_cli_ambient(tmp_path, capsys):
    out = tmp_path / "scene"
    assert main(["render", "sphere", "--model", "wolff", "--lights", "hemisphere:16",
                 "--out", str(out), "--size", "40,40"]) == 0
    capsys.readouterr()
    assert main(["ps", str(out), "--model", "wolff", "--ambient", "estimate", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert len(res["ambient"]) == 16 and "ambient offsets estimated" in res["message"]
    assert np.abs(res["ambient"]).max() < 1e-3  # a render has none
