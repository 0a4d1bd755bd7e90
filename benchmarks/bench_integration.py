"""Normal integration: accuracy on the analytic vase and DiLiGenT, and time against size.

* The vase of Quéau's survey (../shared/data/queau_integration_vase): RMSE after removing the
  constant (goal <= 0.10 for poisson and bilateral).
* DiLiGenT ground-truth normals and depth, perspective with K (9 objects): mean absolute depth
  error after median-ratio scaling, mm (Cao et al.'s protocol; goals: poisson <= 4.23 mean,
  bilateral <= 1.50 mean).
* ``"dct"`` on 1024 x 1024 against one scipy.fft dctn + idctn pair, same run (goal <= 3x).
* Time against pixel count from 128^2 to 2048^2 per method (a sphere cap, exact normals).

The accuracy cases (vase, DiLiGenT) are those of ``sfs bench --suite integration``
(``sfs/bench/integration.py``); this script adds speed and scaling. Prints tables and writes
``benchmarks/results/integration.json``.

    python benchmarks/bench_integration.py [--max-size 2048] [--out FILE] [--only diligent]

``--only diligent`` runs the DiLiGenT table alone (both methods; prints it and writes no JSON
unless ``--out`` is given).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.fft import dctn, idctn

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _meta import best_of, data_dir, metadata, run_rows, write_json  # noqa: E402

import datasets_synth as ds  # noqa: E402
from sfs import integrate  # noqa: E402
from sfs.bench.integration import DILIGENT, real_cases  # noqa: E402


def _diligent(out):
    """MADE and time per DiLiGenT object, both methods, into out["diligent"]."""
    out["diligent"] += run_rows(real_cases(vase=False))


def _print_diligent(out):
    print("\n| DiLiGenT (perspective) | poisson MADE (mm) | time (s) | bilateral MADE (mm) | "
          "time (s) |\n|---|---|---|---|---|")
    for obj in DILIGENT:
        rp = next(r for r in out["diligent"] if r["object"] == obj and r["method"] == "poisson")
        rb = next(r for r in out["diligent"] if r["object"] == obj and r["method"] ==
                  "bilateral")
        print(f"| {obj} | {rp['made_mm']:.3f} | {rp['time_s']:.2f} | {rb['made_mm']:.3f} | "
              f"{rb['time_s']:.2f} |")
    for method in ("poisson", "bilateral"):
        rows = [r for r in out["diligent"] if r["method"] == method]
        print(f"| mean / total ({method}) | {np.mean([r['made_mm'] for r in rows]):.3f} | "
              f"{sum(r['time_s'] for r in rows):.1f} | | |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-size", type=int, default=2048)
    ap.add_argument("--out", default=None)
    ap.add_argument("--only", choices=("diligent",), default=None,
                    help="run one part of the benchmark")
    args = ap.parse_args(argv)
    data_dir()  # exits when the real data is absent
    out: dict = {"metadata": metadata(), "vase": [], "diligent": [], "dct_speed": {},
                 "scaling": []}

    if args.only == "diligent":
        _diligent(out)
        _print_diligent(out)
        if args.out:
            print(f"wrote {write_json('integration', out, args.out)}", file=sys.stderr)
        return 0

    out["vase"] = run_rows(real_cases(vase=True, objects=()))
    _diligent(out)

    z = np.random.default_rng(0).random((1024, 1024))
    bare = best_of(lambda: idctn(dctn(z, type=2, norm="ortho"), type=2, norm="ortho"), 3)
    full = np.ones((1024, 1024), bool)
    sc = ds.ripple((1024, 1024))
    normals = sc.surface(*np.meshgrid(np.arange(1024.0), np.arange(1024.0)))[2]
    t = best_of(lambda: integrate(normals, full, method="dct"), 3)
    out["dct_speed"] = {"dct_ms": 1e3 * t, "bare_pair_ms": 1e3 * bare, "ratio": t / bare,
                        "goal": 3.0}
    print(f"dct 1024^2: {1e3 * t:.1f} ms, bare dctn+idctn {1e3 * bare:.1f} ms, ratio "
          f"{t / bare:.2f} (goal <= 3)", file=sys.stderr)

    size = 128
    while size <= args.max_size:
        scene = ds.sphere((size, size), 0.45 * size)
        x, y = np.meshgrid(np.arange(float(size)), np.arange(float(size)))
        _, _, nrm = scene.surface(x, y)
        cap = (x - (size - 1) / 2) ** 2 + (y - (size - 1) / 2) ** 2 < (0.4 * size) ** 2
        for method in ("fft", "dct", "poisson", "bilateral"):
            if method == "bilateral" and size > 1024:
                continue
            t0 = time.perf_counter()
            integrate(nrm, cap, method=method)  # fft/dct: the full frame, zero outside cap
            dt = time.perf_counter() - t0
            out["scaling"].append({"size": size, "pixels": size * size, "method": method,
                                   "time_s": dt})
            print(f"{size:>5}^2 {method:<10} {dt:.3f} s", file=sys.stderr)
        size *= 2

    print("| vase | RMSE | time (s) |\n|---|---|---|")
    for r in out["vase"]:
        print(f"| {r['method']} | {r['rmse']:.4f} | {r['time_s']:.2f} |")
    _print_diligent(out)
    ds_ = out["dct_speed"]
    print(f"\ndct 1024^2: {ds_['dct_ms']:.1f} ms = {ds_['ratio']:.2f}x one dctn + idctn pair")
    print("\n| pixels | " + " | ".join(("fft", "dct", "poisson", "bilateral")) + " |")
    print("|---|---|---|---|---|")
    for sz in sorted({r["size"] for r in out["scaling"]}):
        row = {r["method"]: r["time_s"] for r in out["scaling"] if r["size"] == sz}
        print(f"| {sz}^2 | " + " | ".join(f"{row[k]:.3f}" if k in row else "-" for k in
                                          ("fft", "dct", "poisson", "bilateral")) + " |")
    path = write_json("integration", out, args.out)
    print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
