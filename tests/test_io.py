"""save/load round trips losslessly; export_diligent writes DiLiGenT's layout faithfully."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from scipy.io import loadmat

import datasets_synth as ds
from reflectance import Wolff


@pytest.fixture(scope="module")
def bundle():
    return ds.render(ds.sphere((40, 50), 16), Wolff(n=1.6), ds.ring(5, 0.7, intensity=[1, 2, 3,
                                                                                       4, 5.0]),
                     noise=0.005, rng=3)


def _assert_same(a, b):
    for k in ("images", "normals", "depth", "mask", "coverage"):
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), k
    assert len(a.contour) == len(b.contour)
    assert all(np.array_equal(c, d) for c, d in zip(a.contour, b.contour, strict=True))
    assert a.model == b.model and a.camera == b.camera and a.provenance == b.provenance
    assert type(a.lights) is type(b.lights)
    assert np.array_equal(a.lights.intensities, b.lights.intensities)


def test_save_load_lossless(bundle, tmp_path):
    path = ds.save(bundle, tmp_path / "scene")
    assert path.suffix == ".npz" and path.with_suffix(".json").is_file()
    back = ds.load(tmp_path / "scene.json")
    _assert_same(bundle, back)
    assert np.array_equal(back.lights.directions, bundle.lights.directions)
    # Perspective camera and point lights too.
    K = np.array([[200.0, 0, 24.5], [0, 200.0, 19.5], [0, 0, 1]])
    p = ds.render(ds.sphere((40, 50), 12, distance=500.0), "lambert",
                  ds.PointLights([[0, 0, 0.0], [50, 0, 10]], [1e4, 2e4]), camera=K)
    ds.save(p, tmp_path / "p.npz")
    back = ds.load(tmp_path / "p")
    _assert_same(p, back)
    assert np.array_equal(back.lights.positions, p.lights.positions) and np.array_equal(back.K, K)


def test_load_bad_files(tmp_path):
    with pytest.raises(ValueError, match="cannot read bundle"):
        ds.load(tmp_path / "missing")
    (tmp_path / "x.json").write_text('{"format": "other"}')
    np.savez(tmp_path / "x.npz", a=1)
    with pytest.raises(ValueError, match="is not an sfs bundle"):
        ds.load(tmp_path / "x")
    with pytest.raises(ValueError, match="bundle must be a SceneBundle"):
        ds.save({"images": 1}, tmp_path / "y")


def test_export_diligent_round_trip(bundle, tmp_path):
    out = ds.export_diligent(bundle, tmp_path / "sphere")
    names = (out / "filenames.txt").read_text().split()
    assert names == [f"{k:03d}.png" for k in range(1, 6)]
    lights = ds.read_lights(out)
    np.testing.assert_allclose(lights.directions, bundle.lights.directions, atol=1e-9)
    for k, name in enumerate(names):
        png = cv2.imread(str(out / name), cv2.IMREAD_UNCHANGED)
        assert png.dtype == np.uint16 and png.shape == (40, 50, 3)
        rgb = png[..., ::-1].astype(float) / 65535 / lights.intensities[k]
        expect = np.maximum(bundle.images[k], 0) / bundle.lights.intensities[k]  # PNGs clip at 0
        # 16-bit quantisation of the stack's range, divided by this light's intensity.
        tol = 0.5 / 65535 / lights.intensities[k].min() * 1.0001
        assert np.abs(rgb - expect[..., None]).max() <= tol
    mask = cv2.imread(str(out / "mask.png"), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(mask > 0, bundle.mask)
    assert np.array_equal(loadmat(out / "Normal_gt.mat")["Normal_gt"], bundle.normals)
    assert np.array_equal(loadmat(out / "Depth_gt.mat")["Depth_gt"], bundle.depth,
                          equal_nan=True)
    contour = json.loads((out / "contour.json").read_text())
    np.testing.assert_allclose(np.array(contour[0]), bundle.contour[0])
    assert json.loads((out / "bundle.json").read_text())["model"]["model"] == "wolff"


def test_read_lights_bad(tmp_path):
    with pytest.raises(ValueError, match="cannot read light directions"):
        ds.read_lights(tmp_path / "none.txt")
    (tmp_path / "light_directions.txt").write_text("0 0 1\n0 0.5 1\n")
    (tmp_path / "light_intensities.txt").write_text("1 1 1\n")
    with pytest.raises(ValueError, match="has 1 rows but"):
        ds.read_lights(tmp_path)
