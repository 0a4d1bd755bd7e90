"""The README's quickstart runs as written."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_quickstart_runs(capsys, tmp_path, monkeypatch):
    text = README.read_text()
    section = text[text.index("## Quickstart"):text.index("## Architecture")]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) >= 2, "README's Quickstart lost its python blocks"
    monkeypatch.chdir(tmp_path)  # the quickstart writes a folder
    namespace: dict = {}  # the blocks read as one session
    for i, block in enumerate(blocks):
        exec(compile(block, f"README-quickstart-{i}", "exec"), namespace)
    out = capsys.readouterr().out
    assert "(3, 128, 128)" in out
    assert "(8, 160, 160) (160, 160, 3) 11304" in out and "True" in out
    assert (tmp_path / "sphere_wolff" / "008.png").is_file()


def test_readme_commands_match_ci():
    ci = (README.parent / ".ci" / "run").read_text()
    text = README.read_text()
    for cmd in ('pip install -e ".[test]"', "python -m pytest -q"):
        assert cmd in text and cmd in ci
