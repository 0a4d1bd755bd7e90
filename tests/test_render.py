"""The renderer: images are what the models say, ground truth is exact (issue 3's evidence)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import datasets_synth as ds
from reflectance import Lambert, OrenNayar, Wolff
from reflectance.profiles import cylinder_maximum


def test_lambert_sphere_equals_analytic_radiance_inside():
    b = ds.render(ds.sphere((160, 160), 60), Lambert(0.7), [0.3, -0.2, 0.9])
    l = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])
    y, x = np.mgrid[0:160, 0:160].astype(float)
    X, Y = x - 79.5, 79.5 - y
    Z = np.sqrt(np.maximum(60**2 - X**2 - Y**2, 0))
    n = np.stack([X, Y, Z], -1) / 60
    expect = 0.7 / np.pi * np.maximum(n @ l, 0)
    full = b.mask & (np.hypot(X, Y) < 60 - 7)  # inside the silhouette's band: centre samples
    np.testing.assert_allclose(b.images[0][full], expect[full], atol=1e-15)
    np.testing.assert_allclose(b.normals[b.mask], n[b.mask], atol=1e-15)
    np.testing.assert_allclose(b.depth[b.mask], Z[b.mask], atol=1e-12)
    assert np.array_equal(b.mask, X**2 + Y**2 < 60**2)


@pytest.mark.parametrize("radius, center", [(60, None), (33.3, (40.2, 51.7))])
def test_sphere_coverage_and_contour(radius, center):
    b = ds.render(ds.sphere((128, 140), radius, center), "lambert", [0, 0, 1], supersample=8)
    assert b.coverage.sum() == pytest.approx(np.pi * radius**2, rel=2e-4)
    assert b.coverage.min() >= 0 and b.coverage.max() <= 1
    cx, cy = center if center is not None else ((140 - 1) / 2, (128 - 1) / 2)
    pts = np.concatenate(b.contour)
    assert np.abs(np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) - radius).max() < 0.01


def test_refuses_a_render_that_cannot_fit_in_memory():
    """Estimated before anything is allocated (issue 17, R7), naming what to make smaller."""
    with pytest.raises(ValueError, match=r"shape \(100000, 100000\) with 1 light\(s\) would "
                                         r"need about [0-9.e+]+ GiB, more than the"):
        ds.render(ds.sphere((100000, 100000), 10), "lambert", [0, 0, 1])
    with pytest.raises(ValueError, match=r"supersample=100000 \(with 2 light\(s\)\) would need"):
        ds.render(ds.sphere((16, 16), 5), "lambert", [[0, 0, 1], [0, 1, 1]],
                  supersample=100000)
    # the estimate grows with the images and with one pixel's quadrature nodes, not s^2 pixels
    from datasets_synth.render import render_memory

    assert render_memory((512, 612), 96, 4) < 2 * render_memory((512, 612), 96, 1)
    assert render_memory((64, 64), 1, 64) < 2**30


def test_no_anti_aliasing_with_supersample_1():
    scene = ds.sphere((40, 40), 13.3)
    b = ds.render(scene, Lambert(), [0, 0, 1], supersample=1)
    assert np.array_equal(b.coverage, b.mask.astype(float))
    _, _, n = scene.surface(*np.meshgrid(np.arange(40.0), np.arange(40.0)))
    np.testing.assert_allclose(b.images[0], n[..., 2] * b.mask / np.pi, atol=1e-15)


def test_wolff_cylinder_maximum_ten_percent_in_from_the_contour():
    # The seed's Fig. 6b: light at 90 degrees to the viewer, in the image plane from the left.
    r = 200
    b = ds.render(ds.cylinder((8, 2 * r + 40), r), Wolff(n=1.7, p=0.95), [-1.0, 0.0, 0.0])
    row = b.images[0, 4]
    cx = (2 * r + 40 - 1) / 2
    j = int(np.argmax(row))
    dist = (j - (cx - r)) / r  # from the left (lit) contour, in radii
    expect = cylinder_maximum(Wolff(n=1.7, p=0.95), np.pi / 2).contour_distance
    assert dist == pytest.approx(expect, abs=1.5 / r)
    assert 0.07 < dist < 0.13
    lam = ds.render(ds.cylinder((8, 2 * r + 40), r), Lambert(), [-1.0, 0.0, 0.0]).images[0, 4]
    assert int(np.argmax(lam)) <= int(np.ceil(cx - r))  # Lambert peaks at the contour


@pytest.mark.parametrize("scene, light", [
    (ds.peaks((64, 80), amplitude=4.0), [-0.8, 0.3, 0.35]),  # sweeps along the columns
    (ds.terrain((72, 60), rms_slope=0.6, rng=5), [0.25, 0.9, 0.3]),  # along the rows
])
def test_cast_shadows_agree_with_an_independent_ray_march(scene, light):
    light = np.asarray(light) / np.linalg.norm(light)
    b = ds.render(scene, Lambert(), light, shadows="cast")
    att = ds.render(scene, Lambert(), light, shadows="attached")
    shadow = (att.images[0] > 0) & (b.images[0] == 0)
    # Brute force: march each lit pixel's ray toward the light in 0.05 px steps on the exact
    # analytic surface until it leaves the image or rises above the surface's maximum.
    h, w = scene.shape
    zmax = np.nanmax(att.depth)
    ref = np.zeros((h, w), bool)
    ts = np.arange(0.05, 400, 0.05)
    for i in range(h):
        for j in range(w):
            if att.images[0, i, j] <= 0:
                continue
            z0 = att.depth[i, j]
            x = j + ts * light[0]
            y = i - ts * light[1]
            zr = z0 + ts * light[2]
            keep = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1) & (zr <= zmax + 1e-9)
            if keep.any():
                zs = scene.surface(x[keep], y[keep])[1]
                ref[i, j] = bool(np.any(zs > zr[keep] + 1e-6))
    lit = att.images[0] > 0
    assert ref[lit].mean() > 0.05  # the test has shadows to find
    disagree = (shadow != ref) & lit
    # The sweep works on the depth sampled at the pixels and interpolates between rows; it may
    # differ from the exact ray march on the shadow's boundary (measured: peaks 55 of 4137 lit
    # pixels, 54 within 1 px of it; terrain 84 of 3429, 80 within 1 px).
    from scipy.ndimage import binary_dilation, binary_erosion

    near_boundary = binary_dilation(binary_dilation(ref) & ~binary_erosion(ref))
    assert disagree.sum() <= 0.03 * lit.sum()
    assert (disagree & ~near_boundary).sum() <= 0.002 * lit.sum()
    # A convex sphere casts no shadow on itself.
    sph = ds.sphere((48, 48), 20)
    a = ds.render(sph, Lambert(), [0.7, 0.1, 0.3], shadows="cast").images
    assert np.array_equal(a, ds.render(sph, Lambert(), [0.7, 0.1, 0.3]).images)


def test_batched_lights_intensities_and_colour():
    scene = ds.sphere((48, 48), 18)
    lights = ds.ring(6, np.radians(40), intensity=np.linspace(0.5, 1.5, 6))
    b = ds.render(scene, Wolff(), lights)
    assert b.images.shape == (6, 48, 48)
    for k in (0, 5):
        one = ds.render(scene, Wolff(), ds.DirectionalLights(lights.directions[k],
                                                              lights.intensities[k]))
        np.testing.assert_allclose(b.images[k], one.images[0], atol=1e-15)
    rgb = ds.DirectionalLights(lights.directions, np.tile([[1.0, 0.5, 0.25]], (6, 1)))
    c = ds.render(scene, Wolff(), rgb)
    assert c.images.shape == (6, 48, 48, 3)
    np.testing.assert_allclose(c.images[..., 1], 0.5 * c.images[..., 0], atol=1e-15)


def test_point_lights_inverse_square():
    scene = ds.sphere((32, 32), 12)
    far = ds.render(scene, Lambert(), ds.PointLights([0, 0, 1e6], 1e12), supersample=1)
    dist = ds.render(scene, Lambert(), [0, 0, 1], supersample=1)
    np.testing.assert_allclose(far.images, dist.images, rtol=1e-4, atol=1e-9)
    near = ds.render(scene, Lambert(), ds.PointLights([0, 0, 100.0], 1e4), supersample=1)
    i, j = 15, 15
    p = np.array([j - 15.5, 15.5 - i, near.depth[i, j]])
    d = np.array([0, 0, 100.0]) - p
    expect = 1e4 / (d @ d) * max(near.normals[i, j] @ d / np.linalg.norm(d), 0) / np.pi
    assert near.images[0, i, j] == pytest.approx(expect, rel=1e-12)


def test_perspective_sphere():
    K = np.array([[300.0, 0, 40.0], [0, 300.0, 35.0], [0, 0, 1]])
    scene = ds.sphere((72, 84), 20, center=(40.0, 35.0), distance=900.0)
    b = ds.render(scene, OrenNayar(sigma=0.3), [0, 0, 1], camera=K)
    assert b.camera["type"] == "perspective" and np.allclose(b.K, K)
    assert np.all(b.depth[b.mask] > 0) and np.all(b.depth[b.mask] < 900)
    # The contour (the rim's projection) lies on the silhouette of the mask.
    pts = np.concatenate(b.contour)
    inside = scene.perspective(pts[:, 0] - 1e-3 * (pts[:, 0] - 40), pts[:, 1]
                               - 1e-3 * (pts[:, 1] - 35), K)[0]
    outside = scene.perspective(pts[:, 0] + 1e-3 * (pts[:, 0] - 40), pts[:, 1]
                                + 1e-3 * (pts[:, 1] - 35), K)[0]
    assert inside.all() and not outside.any()
    # Normals are perpendicular to the viewing ray on the rim, facing the viewer inside.
    n_in = b.normals[b.mask]
    assert np.all(n_in[:, 2] > -1e-9)
    assert b.images.max() > 0


def test_noise_models_reproducible_by_seed():
    scene = ds.sphere((40, 40), 15)
    a = ds.render(scene, Lambert(), [0, 0, 1], noise=0.01, rng=7)
    b = ds.render(scene, Lambert(), [0, 0, 1], noise=0.01, rng=7)
    c = ds.render(scene, Lambert(), [0, 0, 1], noise=0.01, rng=8)
    clean = ds.render(scene, Lambert(), [0, 0, 1])
    assert np.array_equal(a.images, b.images) and not np.array_equal(a.images, c.images)
    resid = a.images - clean.images
    assert resid.std() == pytest.approx(0.01 * clean.images.max(), rel=0.1)
    assert a.provenance["seed"] == 7
    q = ds.render(scene, Lambert(), [0, 0, 1], rng=1,
                  noise=ds.SensorNoise(poisson_gain=1000.0, bits=8, saturation=0.8))
    levels = q.images / (0.8 * clean.images.max()) * 255
    assert np.allclose(levels, np.round(levels), atol=1e-9)
    assert q.images.max() <= 0.8 * clean.images.max() + 1e-15


def test_torch_device_matches_numpy():
    scene = ds.sphere((40, 40), 15)
    a = ds.render(scene, Wolff(), ds.ring(3, 0.6), device="cpu")
    b = ds.render(scene, Wolff(), ds.ring(3, 0.6))
    np.testing.assert_allclose(a.images, b.images, atol=1e-13)
    assert a.provenance["device"] == "cpu" and torch.cuda.is_available() in (True, False)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(scene="teapot"), "unknown scene"),
        (dict(model="phong"), "unknown model"),
        (dict(lights=[0, 0, -1.0]), "below the horizon"),
        (dict(lights=[[0, 0, 0.0]]), "non-zero"),
        (dict(lights=np.ones((2, 2))), r"directions must have shape \(K, 3\)"),
        (dict(shadows="soft"), "shadows must be one of"),
        (dict(supersample=0), "supersample must be a positive integer"),
        (dict(noise=-0.1), "noise must be None, a float >= 0"),
        (dict(camera=np.eye(2)), "K must be a finite 3x3"),
        (dict(lights=lambda: ds.DirectionalLights([0, 0, 1], [-1.0])),
         "intensities must be finite"),
        (dict(shadows="cast", lights=lambda: ds.PointLights([[0, 0, 50.0]])),
         "shadows='cast' needs directional lights"),
        (dict(scene=ds.sphere((8, 8), 2, center=(50, 50))), "empty mask"),
    ],
)
def test_bad_input(kwargs, match):
    args = dict(scene=ds.sphere((16, 16), 5), model="lambert", lights=[0, 0, 1.0])
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        if callable(args["lights"]):
            args["lights"] = args["lights"]()
        ds.render(args.pop("scene"), args.pop("model"), args.pop("lights"), **args)


def test_a_band_batch_without_surface_nodes_renders():
    # 212 px: one batch of the silhouette's band has no node on the sphere (it used to call the
    # shading with empty arrays and raise "normals must not be empty")
    b = ds.render(ds.sphere((212, 212), 100), "lambert", ds.hemisphere(24))
    ref = ds.render(ds.sphere((213, 213), 100), "lambert", ds.hemisphere(24))
    assert np.isfinite(b.images).all()
    np.testing.assert_allclose(b.images.sum((1, 2)), ref.images.sum((1, 2)), rtol=1e-3)


def test_perspective_cast_shadows_of_a_raised_block_are_exact():
    """A block whose front face is at depth 80 on a wall at depth 100, seen by a pinhole camera.
    As a depth map the block is a prism from the wall to its face; a wall point X is shadowed
    when its ray toward the light, between the wall's depth and the face's, passes over the
    face's image rectangle (the segment from X's pixel to the ray's image at depth 80, sampled
    densely here: an independent construction)."""
    from scipy.ndimage import binary_dilation

    h, w, f = 90, 100, 120.0
    K = np.array([[f, 0, 49.5], [0, f, 44.5], [0, 0, 1]])
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    ray = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T  # OpenCV frame
    half = 12.0 / 80.0  # the face: |x / z|, |y / z| <= half, so a rectangle in the image
    block = (np.abs(ray[..., 0]) <= half) & (np.abs(ray[..., 1]) <= half)
    depth = np.where(block, 80.0, 100.0)
    light = np.array([0.45, -0.3, 0.84])
    light /= np.linalg.norm(light)
    lc = np.array([light[0], -light[1], -light[2]])
    s = np.linspace(0.0, (80.0 - 100.0) / lc[2], 2001)[1:]
    Q = ray[..., None, :] * 100.0 + s[:, None] * lc  # (H, W, S, 3)
    inside = (np.abs(Q[..., 0] / Q[..., 2]) <= half) & (np.abs(Q[..., 1] / Q[..., 2]) <= half)
    expect = ~block & inside.any(-1)
    got = ds.cast_shadow_mask_perspective(depth, K, light)
    assert expect.sum() > 300 and not got[block].any()
    edge = binary_dilation(expect ^ binary_dilation(expect)) | binary_dilation(block)
    assert np.array_equal(got[~edge], expect[~edge])
    assert (got != expect).sum() <= 0.1 * expect.sum()


@pytest.mark.parametrize("scene, light", [
    (ds.peaks((64, 80), amplitude=4.0), [-0.8, 0.3, 0.35]),
    (ds.terrain((72, 60), rms_slope=0.6, rng=5), [0.25, 0.9, 0.3]),
])
def test_perspective_cast_shadows_tend_to_the_orthographic_sweep(scene, light):
    """A camera 1e6 px away with the matching focal length is orthographic to 1e-4 px."""
    light = np.asarray(light) / np.linalg.norm(light)
    height = ds.render(scene, Lambert(), light).depth
    h, w = scene.shape
    D = 1e6
    K = np.array([[D, 0, (w - 1) / 2], [0, D, (h - 1) / 2], [0, 0, 1]])
    ortho = ds.cast_shadow_mask(height, light)
    persp = ds.cast_shadow_mask_perspective(D - height, K, light, tol=1e-12)
    lit = np.isfinite(height)
    # The sweep interpolates along one axis, the march bilinearly: they may differ on the
    # shadow's boundary only.
    assert ortho[lit].mean() > 0.05
    assert (ortho != persp)[lit].mean() <= 0.02


def test_perspective_render_with_cast_shadows():
    depth = 200.0 - ds.render(ds.peaks((48, 48), amplitude=4.0), Lambert(), [0, 0, 1.0]).depth
    K = np.array([[300.0, 0, 23.5], [0, 300.0, 23.5], [0, 0, 1]])
    scene = ds.from_depth(depth, K=K)
    light = np.array([-0.8, 0.3, 0.35]) / np.linalg.norm([-0.8, 0.3, 0.35])
    cast = ds.render(scene, Lambert(), light, camera=K, shadows="cast")
    att = ds.render(scene, Lambert(), light, camera=K)
    mask = ds.cast_shadow_mask_perspective(np.where(att.mask, depth, np.nan), K, light)
    dark = mask & (att.images[0] > 0)
    assert dark.sum() > 20
    np.testing.assert_array_equal(cast.images[0][dark], 0.0)
    np.testing.assert_array_equal(cast.images[0][~mask], att.images[0][~mask])
