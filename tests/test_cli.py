"""The sfs console script: in-process (main(argv)) and as a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys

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
