"""The command line as a whole: every subcommand as a subprocess, good and bad input, and the
exit codes (0 success, 1 bad input with one line on stderr, 2 solver failure)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sfs import main


def _cli(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "sfs.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def _one_line_bad_input(proc, match):
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    assert match in proc.stderr.strip().splitlines()[-1]
    assert len([ln for ln in proc.stderr.splitlines() if ln.startswith("sfs")]) == 1


def test_a_rendered_folder_feeds_sfs_ps_subprocess(tmp_path):
    folder = tmp_path / "scene"
    assert _cli("render", "sphere", "--model", "wolff", "--lights", "hemisphere:12", "--out",
                folder, "--size", "32,32").returncode == 0
    proc = _cli("ps", folder, "--model", "wolff", "--json", "--out", tmp_path / "n.npz")
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["method"] == "model" and res["mean_angular_error_deg"] < 1.0
    proc = _cli("integrate", tmp_path / "n.npz", "--json", "--out", tmp_path / "z.npy")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["success"] and np.load(tmp_path / "z.npy").shape == (32, 32)


@pytest.mark.parametrize("args, match", [
    (["info", "--bogus"], "unrecognized arguments"),
    (["render", "teapot", "--lights", "0,0,1", "--out", "x"], "unknown scene 'teapot'"),
    (["ps", "/nonexistent/folder"], "does not exist"),
    (["integrate", "/nonexistent/n.npy"], "cannot read normals"),
])
def test_bad_input_subprocess(args, match):
    _one_line_bad_input(_cli(*args), match)


def test_solver_failure_is_exit_code_2(tmp_path, capsys, monkeypatch):
    import datasets_synth as ds
    import sfs.integration

    b = ds.render(ds.sphere((24, 24), 9), "lambert", [0.5, 0.3, 0.81])
    np.save(tmp_path / "img.npy", b.images[0])
    # not converged: reported in the result, exit code 2
    assert main(["sfs", str(tmp_path / "img.npy"), "--light", "0.5,0.3,0.81", "--method",
                 "horn", "--max-iter", "1", "--json"]) == 2
    assert json.loads(capsys.readouterr().out)["success"] is False
    # a solver that raises: one line on stderr, exit code 2
    np.save(tmp_path / "n.npy", b.normals)

    def broken(*args, **kwargs):
        raise RuntimeError("factorisation failed")

    monkeypatch.setattr(sfs.integration, "integrate", broken)
    assert main(["integrate", str(tmp_path / "n.npy")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["sfs integrate: solver failure: RuntimeError: factorisation failed"]


def test_every_subcommand_is_listed_and_has_json(capsys):
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    for cmd in ("info", "render", "ps", "integrate", "sfs", "bench"):
        assert cmd in text
        assert main([cmd, "--help"]) == 0
        assert "--json" in capsys.readouterr().out
