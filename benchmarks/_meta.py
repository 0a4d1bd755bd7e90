"""Shared by the benchmark scripts: the package's run metadata, and JSON into results/."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from sfs.bench._meta import best_of, find_data, metadata
from sfs.bench._meta import write_json as _write

RESULTS = Path(__file__).resolve().parent / "results"
__all__ = ["RESULTS", "best_of", "data_dir", "metadata", "run_rows", "write_json"]


def data_dir() -> Path:
    """The real data: $SFS_DATA, else ../shared/data beside the checkout (exits when absent)."""
    p = find_data()
    if p is None:
        sys.exit("real data not found: set SFS_DATA or put ../shared/data beside the checkout")
    return p


def write_json(name: str, payload: dict[str, Any], out: str | os.PathLike | None = None) -> Path:
    return _write(Path(out) if out else RESULTS / f"{name}.json", payload)


def run_rows(cases, seed: int = 0) -> list[dict[str, Any]]:
    """Run ``sfs.bench`` cases serially: one row per case (its parameters, then its results),
    progress on stderr."""
    from sfs.bench import run_cases

    def progress(i, n, case, res):
        what = res.get("error") or ", ".join(f"{k} {v:.3f}" for k, v in res.items()
                                             if isinstance(v, float))
        print(f"[{i}/{n}] {case.name}: {what}", file=sys.stderr, flush=True)

    results = run_cases(cases, seed=seed, progress=progress)
    return [{**c.params, **{k: v for k, v in r.items() if k != "case_time_s"}}
            for c, r in zip(cases, results, strict=True)]
