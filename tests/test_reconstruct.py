"""``sfs.reconstruct`` and ``sfs reconstruct``: a capture folder to lights, normals, depth, mesh.

The folders are the classic course layout, built here from renders: ``cat/cat.0.tga`` ...,
``cat.mask.tga``, a count-prefixed ``lights.txt`` one folder up and a ``chrome/`` folder of
mirror-sphere photographs under the same lights.
"""

from __future__ import annotations

import json
from functools import cache

import imageio.v3 as iio
import numpy as np
import pytest
import trimesh

import datasets_synth as ds
from sfs import main
from sfs.export import read_map, read_normal_map
from sfs.metrics import angular_error
from sfs.reconstruct import OUTPUT_FILES, RECONSTRUCTION_STAGES, reconstruct

LIGHTS = ds.hemisphere(12, max_slant=np.radians(50))


@cache
def _renders():
    obj = ds.render(ds.sphere((48, 48), 20), "lambert", LIGHTS, supersample=2)
    chrome = ds.render_mirror_sphere((96, 96), 40, LIGHTS, supersample=4)
    return obj, chrome


def _tga(path, img):
    iio.imwrite(path, np.round(np.clip(img, 0, 1) * 255).astype(np.uint8))


def _course(root):
    """The course layout: the object, its mask, the lights one folder up and a chrome sphere."""
    obj, chrome = _renders()
    cat, ball = root / "cat", root / "chrome"
    cat.mkdir()
    ball.mkdir()
    scale = 0.9 / obj.images.max()
    for k in range(len(LIGHTS)):
        _tga(cat / f"cat.{k}.tga", obj.images[k] * scale)
        _tga(ball / f"chrome.{k}.tga", chrome.images[k])
    _tga(cat / "cat.mask.tga", obj.mask.astype(float))
    _tga(ball / "chrome.mask.tga", chrome.mask.astype(float))
    d = LIGHTS.directions
    (root / "lights.txt").write_text(f"{len(d)}\n" + "".join(f"{x:.6f} {y:.6f} {z:.6f}\n"
                                                            for x, y, z in d))
    return cat, ball


def _lit(b):
    return (np.einsum("hwc,kc->hwk", b.normals, b.lights.directions) > 0).all(-1) & b.mask


def test_the_course_layout_runs_through_sfs_reconstruct(tmp_path, capsys):
    cat, _ = _course(tmp_path)
    out = tmp_path / "out"
    code = main(["reconstruct", str(cat), "--linearize", "none", "--out", str(out), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["success"] and summary["lights"] == len(LIGHTS)
    assert set(summary["files"]) == set(OUTPUT_FILES)
    assert json.loads((out / "summary.json").read_text())["pixels"] == summary["pixels"]
    obj, _ = _renders()
    normals, valid = read_normal_map(out / "normals.png")
    assert valid.sum() == summary["pixels"] and not (valid & ~obj.mask).any()
    assert np.median(angular_error(normals, obj.normals)[valid & _lit(obj)]) < 1.0  # 8-bit
    depth, dvalid = read_map(out / "depth.tiff")
    assert np.array_equal(dvalid, valid)
    mesh = trimesh.load(out / "mesh.ply", process=False)
    assert len(mesh.vertices) == valid.sum() == summary["mesh"]["vertices"]
    # orthographic: the vertices are the pixel grid with the depth as z
    v, u = np.nonzero(valid)
    np.testing.assert_allclose(mesh.vertices[:, 0], u - 23.5, atol=1e-5)
    np.testing.assert_allclose(mesh.vertices[:, 1], 23.5 - v, atol=1e-5)
    np.testing.assert_allclose(mesh.vertices[:, 2], depth[valid], rtol=1e-6, atol=1e-4)
    lights = json.loads((out / "lights.json").read_text())
    np.testing.assert_allclose(lights["directions"], LIGHTS.directions, atol=1e-6)


def test_calibrating_from_the_chrome_folder_gives_the_same_surface(tmp_path):
    cat, ball = _course(tmp_path)
    (tmp_path / "lights.txt").unlink()  # the lights come from the sphere alone
    res = reconstruct(cat, calibrate=ball, sphere="chrome", linearize="none")
    assert res.success, res.message
    cos = np.clip(np.sum(res.light_directions * LIGHTS.directions, -1), -1, 1)
    assert np.degrees(np.arccos(cos)).max() < 0.5  # 8-bit mirror photographs
    obj, _ = _renders()
    lit = res.valid & _lit(obj)
    assert np.median(angular_error(res.normals, obj.normals)[lit]) < 1.0
    assert res.calibration is not None and res.calibration.success
    assert len(res.mesh.vertices) == res.valid.sum() and len(res.mesh.faces) > 0
    with pytest.raises(ValueError, match="lights or calibrate"):
        reconstruct(cat, LIGHTS.directions, calibrate=ball)


def test_the_callback_sees_every_stage_and_can_stop(tmp_path):
    cat, _ = _course(tmp_path)
    seen = []
    res = reconstruct(cat, linearize="none", callback=lambda r: seen.append(r.method))
    assert seen == list(RECONSTRUCTION_STAGES) and res.success
    assert set(res.stage_times) == set(RECONSTRUCTION_STAGES)

    def stop(r):
        if r.method == "normals":
            raise StopIteration

    res = reconstruct(cat, linearize="none", callback=stop)
    assert not res.success and "stopped" in res.message and res.mesh is None
    assert res.depth is None and np.isfinite(res.normals[res.valid]).all()


def test_several_folders_one_result_folder_each(tmp_path, capsys):
    cat, _ = _course(tmp_path)
    other = tmp_path / "cat2"
    other.mkdir()
    for f in cat.iterdir():
        (other / f.name.replace("cat.", "cat2.")).write_bytes(f.read_bytes())
    out = tmp_path / "out"
    assert main(["reconstruct", str(cat), str(other), "--lights", str(tmp_path / "lights.txt"),
                 "--linearize", "none", "--out", str(out), "--json", "--quiet"]) == 0
    summaries = json.loads(capsys.readouterr().out)
    assert [s["name"] for s in summaries] == ["cat", "cat2"]
    assert summaries[0]["pixels"] == summaries[1]["pixels"]
    for name in ("cat", "cat2"):
        assert (out / name / "mesh.ply").is_file() and (out / name / "normals.png").is_file()
    assert main(["reconstruct", str(cat), str(cat), "--out", str(out)]) == 1
    assert "same name" in capsys.readouterr().err


def test_the_progress_bar_is_drawn_on_a_terminal_only(tmp_path, capsys, monkeypatch):
    cat, _ = _course(tmp_path)
    argv = ["reconstruct", str(cat), "--linearize", "none", "--out", str(tmp_path / "o")]
    assert main(argv) == 0
    assert capsys.readouterr().err == ""  # not a terminal: nothing but errors on stderr
    monkeypatch.setattr("sys.stderr.isatty", lambda: True)
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert err.count("\r") == len(RECONSTRUCTION_STAGES) and err.endswith("\n")
    assert "5/5 cat: mesh" in err
    assert main(argv + ["--quiet"]) == 0 and capsys.readouterr().err == ""


def test_a_perspective_capture_gives_a_back_projected_mesh(tmp_path):
    K = np.array([[150.0, 0, 23.5], [0, 150.0, 23.5], [0, 0, 1]])
    scene = ds.sphere((48, 48), 18, distance=400.0)
    b = ds.render(scene, "lambert", LIGHTS, camera=K, supersample=2)
    folder = ds.export_diligent(b, tmp_path / "objPNG")
    res = reconstruct(folder)
    assert res.success and res.K is not None and np.allclose(res.K, K)
    valid = res.valid
    assert np.median(angular_error(res.normals, b.normals)[valid & _lit(b)]) < 0.5
    v, u = np.nonzero(valid)
    z = res.depth[valid]
    x, y, zz = res.mesh.vertices.T
    np.testing.assert_allclose(x, (u - 23.5) * z / 150.0, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(y, -(v - 23.5) * z / 150.0, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(zz, -z, rtol=1e-12)
    # the mesh's faces face the camera (at the origin) and follow the sphere's normals
    centres = res.mesh.triangles_center
    assert (np.einsum("fc,fc->f", res.mesh.face_normals, -centres) > 0).mean() > 0.99


def test_ambient_offsets_through_sfs_reconstruct(tmp_path, capsys):
    obj, _ = _renders()
    cat = tmp_path / "cat"
    cat.mkdir()
    offset = 12 / 255  # room light in every photograph
    scale = 0.8 / obj.images.max()
    for k in range(len(LIGHTS)):
        _tga(cat / f"cat.{k}.tga", obj.images[k] * scale + offset)
    _tga(cat / "cat.mask.tga", obj.mask.astype(float))
    d = LIGHTS.directions
    (tmp_path / "lights.txt").write_text(f"{len(d)}\n" + "".join(
        f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in d))
    errs = {}
    for extra in ([], ["--ambient", "estimate"]):
        out = tmp_path / f"out{len(extra)}"
        assert main(["reconstruct", str(cat), "--linearize", "none", "--method", "robust",
                     "--out", str(out), "--json", *extra]) == 0
        summary = json.loads(capsys.readouterr().out)
        normals, valid = read_normal_map(out / "normals.png")
        errs[bool(extra)] = np.median(angular_error(normals, obj.normals)[valid & obj.mask])
    amb = np.asarray(summary["ps"]["ambient"])
    assert amb.shape[0] == len(LIGHTS)
    # the 8-bit offset, read in the images' units (the reader scales 255 to 1), whatever light
    np.testing.assert_allclose(amb, offset, atol=1.5 / 255)
    assert errs[True] < errs[False] / 2
