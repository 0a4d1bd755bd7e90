"""The sfs console script: in-process (main(argv)) and as a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import reflectance
from sfs import main


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"sfs {reflectance.__version__}"


def test_help(capsys):
    assert main(["--help"]) == 0
    assert "info" in capsys.readouterr().out


def test_info_text(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    for name in reflectance.available_models():
        assert name in out
    assert "Wolff(n=1.5, p=0.95, mode='constant')" in out
    assert "Torch GPU:" in out and "numpy" in out


def test_info_json(capsys):
    assert main(["info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["models"]["oren-nayar"]["parameters"] == {"albedo": 1.0, "sigma": 0.0,
                                                         "variant": "full"}
    assert info["models"]["wolff-oren-nayar"]["experimental"] is True
    assert info["versions"]["torch"].startswith("2.")
    assert isinstance(info["devices"]["cuda"], bool)


def test_bad_input_exit_code_1_one_line(capsys):
    assert main(["bogus"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "invalid choice" in err[0]


@pytest.mark.parametrize("args, code", [(["--version"], 0), (["info", "--json"], 0),
                                        (["nope"], 1)])
def test_console_script_subprocess(args, code):
    proc = subprocess.run([sys.executable, "-m", "sfs.cli", *args], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == code
    if code == 1:
        assert "Traceback" not in proc.stderr


def test_render_writes_a_diligent_folder(tmp_path, capsys):
    import datasets_synth as ds

    out = tmp_path / "ball"
    code = main(["render", "sphere", "--model", "wolff", "--param", "n=1.7", "--lights",
                 "ring:6:35", "--out", str(out), "--size", "48,56", "--seed", "2", "--noise",
                 "0.01", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["lights"] == 6 and summary["shape"] == [48, 56]
    assert summary["model"] == {"model": "wolff", "n": 1.7, "p": 0.95, "mode": "constant"}
    names = (out / "filenames.txt").read_text().split()
    assert len(names) == 6 and all((out / n).is_file() for n in names)
    lights = ds.read_lights(out)
    np.testing.assert_allclose(lights.directions[:, 2], np.cos(np.radians(35)), atol=1e-9)
    # Same seed, same images.
    main(["render", "sphere", "--model", "wolff", "--param", "n=1.7", "--lights", "ring:6:35",
          "--out", str(tmp_path / "again"), "--size", "48,56", "--seed", "2", "--noise", "0.01"])
    assert (out / "003.png").read_bytes() == (tmp_path / "again" / "003.png").read_bytes()


@pytest.mark.parametrize("argv, match", [
    (["render", "teapot", "--lights", "0,0,1"], "unknown scene 'teapot'"),
    (["render", "sphere", "--lights", "bogus"], "--lights 'bogus'"),
    (["render", "sphere", "--lights", "0,0,-1"], "below the horizon"),
    (["render", "sphere", "--lights", "0,0,1", "--param", "sigma=1"], "unknown parameter"),
    (["render", "sphere", "--lights", "0,0,1", "--size", "0,4"], "--size must be positive"),
    (["render", "sphere", "--lights", "0,0,1", "--param", "n"], "--param expects k=v"),
    (["render", "sphere"], "required"),
])
def test_render_bad_input(argv, match, tmp_path, capsys):
    if "--out" not in argv and argv != ["render", "sphere"]:
        argv = argv + ["--out", str(tmp_path / "x")]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0]


def test_render_subprocess(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sfs.cli", "render", "vase", "--lights",
                           "hemisphere:4", "--out", str(tmp_path / "v"), "--size", "40,40"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "v" / "004.png").is_file()


def test_ps_on_a_rendered_folder(tmp_path, capsys):
    out = tmp_path / "scene"
    assert main(["render", "sphere", "--model", "wolff", "--lights", "hemisphere:16",
                 "--out", str(out), "--size", "40,40"]) == 0
    capsys.readouterr()
    assert main(["ps", str(out), "--method", "robust", "--json", "--out",
                 str(tmp_path / "n.npz")]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["method"] == "robust" and 0.5 < res["mean_angular_error_deg"] < 6
    assert "median_angular_error_deg" in res
    robust = res["mean_angular_error_deg"]
    assert np.load(tmp_path / "n.npz")["normals"].shape == (40, 40, 3)
    assert main(["ps", str(out), "--model", "wolff", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    # 16-bit PNGs and anti-aliased rim pixels keep it from exact.
    assert res["method"] == "model" and res["mean_angular_error_deg"] < min(0.5, robust / 3)
    assert main(["ps", str(out), "--out", str(tmp_path / "n.png")]) == 0
    assert "| lstsq | lambert |" in capsys.readouterr().out
    assert (tmp_path / "n.png").is_file()
    # --fit: the shared parameters in the JSON (the render's n is the default 1.5)
    assert main(["ps", str(out), "--model", "wolff", "--param", "n=1.3", "--fit", "n",
                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["params"]["n"] == pytest.approx(1.5, abs=0.15) and res["at_bound"] == []
    assert main(["ps", str(out), "--fit", "n"]) == 1  # fit= needs the model method


def test_render_a_perspective_camera_that_sfs_ps_reads(tmp_path, capsys):
    K = np.array([[120.0, 0, 19.5], [0, 120.0, 19.5], [0, 0, 1]])
    np.savetxt(tmp_path / "K.txt", K)
    out = tmp_path / "scene"
    assert main(["render", "sphere", "--model", "wolff-ggx", "--param", "roughness=0.3",
                 "--lights", "hemisphere:16", "--out", str(out), "--size", "40,40",
                 "--K", str(tmp_path / "K.txt"), "--shadows", "cast", "--json"]) == 0
    capsys.readouterr()
    np.testing.assert_allclose(np.loadtxt(out / "K.txt"), K)  # the folder carries its camera
    assert main(["ps", str(out), "--model", "wolff-ggx", "--param", "roughness=0.3",
                 "--json"]) == 0
    persp = json.loads(capsys.readouterr().out)
    assert main(["ps", str(out), "--model", "wolff-ggx", "--param", "roughness=0.3",
                 "--K", str(tmp_path / "ortho.txt"), "--json"]) == 1  # no such file: bad input
    capsys.readouterr()
    # the folder's K gives every pixel its view: 16-bit PNGs and rim pixels keep it from exact
    from reflectance import WolffGGX
    from sfs import error_summary, photometric_stereo, read_diligent

    cap = read_diligent(out)
    ortho = photometric_stereo(cap.images, cap.light_directions, cap.mask,
                               model=WolffGGX(roughness=0.3))
    e_ortho = error_summary(ortho.normals, cap.normals, cap.mask)["mean_angular_error_deg"]
    assert persp["mean_angular_error_deg"] < min(0.5, 0.75 * e_ortho)  # 0.19 against 0.31


@pytest.mark.parametrize("argv, match", [
    (["ps", "/nonexistent/folder"], "does not exist"),
    (["ps", ".", "--method", "magic"], "method must be one of"),
])
def test_ps_bad_input(argv, match, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a.png").write_bytes(b"")  # a folder with an unreadable image
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and (match in err[0] or "cannot read" in err[0] or "no light" in
                              err[0])


def test_integrate_command(tmp_path, capsys):
    import datasets_synth as ds

    scene = ds.sphere((40, 40), 15)
    b = ds.render(scene, "lambert", [0, 0, 1])
    np.save(tmp_path / "n.npy", b.normals)
    np.save(tmp_path / "m.npy", b.mask & (b.normals[..., 2] > 0.2))
    assert main(["integrate", str(tmp_path / "n.npy"), "--mask", str(tmp_path / "m.npy"),
                 "--out", str(tmp_path / "z.npy"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["method"] == "poisson" and res["success"] and res["components"] == 1
    z = np.load(tmp_path / "z.npy")
    m = np.load(tmp_path / "m.npy")
    e = z[m] - b.depth[m]
    assert np.sqrt(np.mean((e - e.mean()) ** 2)) < 0.1
    assert main(["integrate", str(tmp_path / "missing.npy")]) == 1
    assert "cannot read normals" in capsys.readouterr().err
