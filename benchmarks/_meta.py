"""Shared by the benchmark scripts: run metadata and JSON output."""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"


def metadata(seed: int | None = None) -> dict[str, Any]:
    """Commit, library versions, machine and seed of this run."""
    from sfs.cli import _torch_devices, _versions

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).parent, timeout=10).stdout.strip() or None
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                    capture_output=True, text=True, cwd=Path(__file__).parent,
                                    timeout=10).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = None, None
    return {
        "commit": commit,
        "dirty": dirty,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "versions": _versions(),
        "machine": {"platform": platform.platform(), "processor": platform.machine(),
                    "cpus": os.cpu_count()},
        "devices": _torch_devices(),
        "seed": seed,
    }


def data_dir() -> Path:
    """The real data: $SFS_DATA, else ../shared/data beside the checkout (exits when absent)."""
    import sys

    env = os.environ.get("SFS_DATA")
    p = Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data"
    if not p.is_dir():
        sys.exit(f"real data not found at {p}: set SFS_DATA")
    return p


def write_json(name: str, payload: dict[str, Any], out: str | os.PathLike | None = None) -> Path:
    path = Path(out) if out else RESULTS / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2, default=float) + "\n")
    return path


def best_of(fn, repeats: int) -> float:
    """Minimum wall time of ``repeats`` calls, after one warm-up call (seconds)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)
