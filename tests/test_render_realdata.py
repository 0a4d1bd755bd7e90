"""Real ground truth through the renderer: DiLiGenT normal maps and light files."""

from __future__ import annotations

import numpy as np
from conftest import REALDATA, data_dir

import datasets_synth as ds
from reflectance import OrenNayar, Wolff

DATA = data_dir()
pytestmark = REALDATA


def test_diligent_normals_rendered_under_the_balls_lights():
    d = np.load(DATA / "diligent_normals" / "cat.npz")
    scene = ds.from_normals(d["normal"].astype(np.float64), d["mask"] > 0,
                            depth=d["depth_gt"], K=d["K"])
    every = ds.read_lights(DATA / "diligent_native" / "ballPNG")
    assert len(every) == 96 and every.intensities.shape == (96, 3)
    lights = ds.DirectionalLights(every.directions[::8], every.intensities[::8])  # 12 of them
    grey = ds.DirectionalLights(lights.directions)
    for model in (Wolff(n=1.5, p=0.95), OrenNayar(sigma=0.3)):
        b = ds.render(scene, model, grey)
        assert b.images.shape == (12, 512, 612)
        expect = model.radiance(scene.normals, lights.directions)
        np.testing.assert_allclose(b.images, expect, atol=1e-15)
        assert np.all(b.images[:, ~scene.mask] == 0)
    # RGB intensities give colour images scaled per channel.
    c = ds.render(scene, Wolff(), lights)
    assert c.images.shape == (12, 512, 612, 3)
    k = 7
    np.testing.assert_allclose(c.images[k, ..., 2], Wolff().radiance(
        scene.normals, lights.directions[k]) * lights.intensities[k, 2], atol=1e-15)
    # The silhouette of a real mask comes back as a closed marching-squares contour.
    assert sum(len(p) for p in c.contour) > 500
