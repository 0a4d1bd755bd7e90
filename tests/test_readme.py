"""The README's quickstart runs as written."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_quickstart_runs(capsys):
    text = README.read_text()
    block = re.search(r"## Quickstart\n\n```python\n(.*?)```", text, re.S)
    assert block, "README has no Quickstart python block"
    exec(compile(block.group(1), "README-quickstart", "exec"), {})
    out = capsys.readouterr().out
    assert "(3, 128, 128)" in out


def test_readme_commands_match_ci():
    ci = (README.parent / ".ci" / "run").read_text()
    text = README.read_text()
    for cmd in ('pip install -e ".[test]"', "python -m pytest -q"):
        assert cmd in text and cmd in ci
