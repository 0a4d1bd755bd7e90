"""Photometric stereo: accuracy on DiLiGenT shapes and the real ball, and least-squares speed.

* Speed: ``method="lstsq"`` on 96 x 512 x 612 against one bare pseudo-inverse GEMM on the same
  pixels, measured in the same run (goal: within 1.5x).
* Real photographs: the DiLiGenT ball (96 images) with every linear method.
* Model-based: DiLiGenT ground-truth normal maps rendered with Lambert, Wolff (n = 1.5, p = 0.95)
  and Oren-Nayar (sigma = 0.3) under the ball's 96 lights, clean and with 1% noise; methods
  lstsq, robust, l1 and the model-based solver with the true model.

The accuracy cases are those of ``sfs bench --suite ps`` (``sfs/bench/ps.py``); this script
adds the speed check. Prints a table and writes ``benchmarks/results/ps.json``. Needs
../shared/data (or $SFS_DATA).

    python benchmarks/bench_ps.py [--objects ball,cat,...] [--stride 1] [--no-noise] [--out FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _meta import best_of, data_dir, metadata, run_rows, write_json  # noqa: E402

from sfs import photometric_stereo, read_diligent  # noqa: E402
from sfs.bench.ps import real_cases  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="ball,cat,pot1")
    ap.add_argument("--stride", type=int, default=1, help="use every n-th pixel (speed)")
    ap.add_argument("--no-noise", action="store_true")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    data = data_dir()
    out: dict = {"metadata": metadata(0), "speed": {}, "real_ball": [], "synthetic": []}

    ball = read_diligent(data / "diligent_native" / "ballPNG", color="gray")
    L = ball.light_directions
    # ---- speed: lstsq against one bare GEMM on the same pixels (the whole image)
    imgs = ball.images.astype(np.float64)
    full = np.ones(ball.shape, bool)
    P = np.linalg.pinv(L)
    flat = imgs.reshape(96, -1)
    bare = best_of(lambda: P @ flat, args.repeats)
    t = best_of(lambda: photometric_stereo(imgs, L, full, method="lstsq"), args.repeats)
    bare = min(bare, best_of(lambda: P @ flat, args.repeats))
    out["speed"] = {"lstsq_ms": 1e3 * t, "bare_gemm_ms": 1e3 * bare, "ratio": t / bare,
                    "goal": 1.5, "shape": [96, 512, 612]}
    print(f"speed: lstsq {1e3 * t:.1f} ms, bare GEMM {1e3 * bare:.1f} ms, ratio {t / bare:.2f}"
          " (goal <= 1.5)", file=sys.stderr)

    # ---- the real ball, and DiLiGenT shapes rendered with each model (the suite's cases)
    cases = real_cases(args.objects.split(","), args.stride, (0.0,) if args.no_noise
                       else (0.0, 0.01))
    for row in run_rows(cases, seed=0):
        if row["object"] == "ball":
            out["real_ball"].append(row)
        else:
            row["rendered_with"] = row.pop("model")
            out["synthetic"].append(row)
    print("\n| object | rendered with | noise | method | mean (deg) | median (deg) | time (s) |")
    print("|---|---|---|---|---|---|---|")
    for r in out["synthetic"]:
        print(f"| {r['object']} | {r['rendered_with']} | {r['noise']:g} | {r['method']} | "
              f"{r['mean_angular_error_deg']:.3f} | {r['median_angular_error_deg']:.3f} | "
              f"{r['time_s']:.1f} |")
    print("\n| real ball | mean (deg) | median (deg) | time (s) |\n|---|---|---|---|")
    for r in out["real_ball"]:
        print(f"| {r['method']} | {r['mean_angular_error_deg']:.3f} | "
              f"{r['median_angular_error_deg']:.3f} | {r['time_s']:.2f} |")
    sp = out["speed"]
    print(f"\nlstsq 96 x 512 x 612: {sp['lstsq_ms']:.1f} ms, bare GEMM {sp['bare_gemm_ms']:.1f} ms "
          f"(ratio {sp['ratio']:.2f})")
    path = write_json("ps", out, args.out)
    print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
