"""The layers of DESIGN.md: reflectance imports nothing of ours; sfs solvers never import
datasets_synth (only the CLI may, lazily inside its commands)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OURS = {"reflectance", "sfs", "datasets_synth"}


def _imports(path: Path):
    """(top-level package, at module level?) for every import in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    module_level = {id(n) for n in tree.body}
    found = []
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        for name in names:
            found.append((name.split(".")[0], id(node) in module_level, node.lineno))
    return found


def _files(pkg: str):
    return sorted((ROOT / pkg).rglob("*.py"))


def test_packages_exist():
    for pkg in OURS:
        assert (ROOT / pkg / "__init__.py").is_file()


def test_reflectance_imports_nothing_of_ours():
    bad = [(f.name, top, ln) for f in _files("reflectance") for top, _, ln in _imports(f)
           if top in OURS - {"reflectance"}]
    assert not bad, f"reflectance must not import sfs or datasets_synth: {bad}"


def test_datasets_synth_imports_only_reflectance():
    bad = [(f.name, top, ln) for f in _files("datasets_synth") for top, _, ln in _imports(f)
           if top == "sfs"]
    assert not bad, f"datasets_synth must not import sfs: {bad}"


def test_sfs_solvers_never_import_datasets_synth():
    bad = []
    for f in _files("sfs"):
        for top, at_module_level, ln in _imports(f):
            if top != "datasets_synth":
                continue
            if f.name == "cli.py" and not at_module_level:
                continue  # the CLI joins the layers, lazily inside its commands
            bad.append((str(f.relative_to(ROOT)), ln))
    assert not bad, f"sfs solvers must not import datasets_synth: {bad}"


def test_the_check_itself_catches_a_violation(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("import numpy\nfrom datasets_synth import render\ndef g():\n    import sfs\n")
    assert _imports(f) == [("numpy", True, 1), ("datasets_synth", True, 2), ("sfs", False, 4)]
