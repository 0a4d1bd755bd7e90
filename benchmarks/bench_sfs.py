"""Shape from shading: accuracy per scene, model and method, and time against image size.

* Spheres (radius 60 px in 160 x 160, oblique light, known mask) rendered with Lambert, Wolff
  and Oren-Nayar, each solved with every model (the model matters), noise-free and with 1%
  noise; the Horn (1990) and Tsai-Shah (1994) baselines on the Lambert sphere.
  Goals: Lambert <= 2 degrees in <= 30 s; Wolff solved with Wolff <= 2 degrees.
* An ellipsoid (radii 56, 38, 29 px in 160 x 160) with Lambert and Wolff, solved with the same
  model: convex, but not the balloon start's shape.
* The classic vase (Zhang et al. 1999) under frontal light, occluding contour from the renderer:
  from the mask and contour alone, with the planar-rim prior (goal <= 5 degrees; also 1%
  noise), and with the silhouette's depth known.
* DiLiGenT ground-truth normals (../shared/data/diligent_normals, half resolution) shaded with
  Lambert and Wolff at two lights, noise-free and with 1% noise, solved with the true model;
  the baselines beside the variational method for Lambert.
* The synthetic perspective bunny of Quéau's SfS toolbox (../shared/data/queau_sfs), frontal
  light, its own image, at half resolution.
* Time against image size from 64^2 to 512^2 (a Lambert sphere filling 3/4 of the image).

Mean angular error of the normals over the mask, degrees. The accuracy cases are those of
``sfs bench --suite sfs`` (``sfs/bench/sfs_suite.py``); this script adds time against size. Prints
tables and writes ``benchmarks/results/sfs.json``.

    python benchmarks/bench_sfs.py [--quick] [--max-size 512] [--out FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _meta import data_dir, metadata, run_rows, write_json  # noqa: E402

import datasets_synth as ds  # noqa: E402
from sfs import angular_error, shape_from_shading  # noqa: E402
from sfs.bench.sfs_suite import OBLIQUE, build  # noqa: E402


def _err(normals, truth, mask) -> float:
    e = angular_error(normals, truth, mask)
    return float(np.nanmean(e[mask]))


def _row(table, **kw):
    table.append(kw)
    print(" | ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in kw.items()), file=sys.stderr)


def scaling(out, max_size):
    """Time against size; each row's time per pixel as a ratio to the 64^2 row's (1 is
    linear), and the log-log slope of time against pixels over all rows."""
    # a small solve first: torch's import and first use are not the 64^2 row's time
    b = ds.render(ds.sphere((32, 32), 12), "lambert", OBLIQUE)
    shape_from_shading(b.images[0], OBLIQUE, model="lambert", mask=b.mask)
    size = 64
    while size <= max_size:
        b = ds.render(ds.sphere((size, size), 0.375 * size), "lambert", OBLIQUE)
        r = shape_from_shading(b.images[0], OBLIQUE, model="lambert", mask=b.mask)
        px = int(b.mask.sum())
        ratio = r.time / px / (out[0]["time_s"] / out[0]["pixels"]) if out else 1.0
        _row(out, size=size, pixels=px, levels=len(r.levels), iterations=r.iterations,
             finest_iterations=r.levels[-1]["iterations"], time_s=r.time,
             finest_time_s=r.levels[-1]["time"], per_pixel_vs_64=ratio,
             mean_deg=_err(r.normals, b.normals, b.mask))
        size *= 2
    if len(out) > 1:
        slope = np.polyfit(np.log([c["pixels"] for c in out]),
                           np.log([c["time_s"] for c in out]), 1)[0]
        for c in out:
            c["loglog_slope"] = float(slope)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer cases (about a minute)")
    ap.add_argument("--max-size", type=int, default=512)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    data_dir()  # exits when the real data is absent
    out: dict = {"metadata": metadata(seed=1), "cases": [], "scaling": []}
    out["cases"] = run_rows(build(few=args.quick, objects=("cat",) if args.quick else
                                  ("cat", "pot1", "bear"), with_bunny=not args.quick), seed=1)
    scaling(out["scaling"], 256 if args.quick else args.max_size)
    path = write_json("sfs", out, args.out)

    print("| scene | light | rendered | solved | method | noise | albedo | mean error (deg) | "
          "time (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c in out["cases"]:
        extra = {"planar_rim": " (planar rim)", "boundary_depth": " (boundary depth known)"}.get(
            c.get("prior"), "")
        print(f"| {c['scene']}{extra} | {c.get('light', 'oblique')} | {c['rendered']} | "
              f"{c['solved']} | {c['method']} | {c['noise']:.0%} | {c['albedo']} | "
              f"{c['mean_deg']:.2f} | {c['time_s']:.1f} |")
    print("\n| size | pixels | levels | iterations (finest) | time (s) | finest level (s) | "
          "time per pixel / 64^2's | mean error (deg) |")
    print("|---|---|---|---|---|---|---|---|")
    for c in out["scaling"]:
        print(f"| {c['size']}^2 | {c['pixels']} | {c['levels']} | {c['iterations']} "
              f"({c['finest_iterations']}) | {c['time_s']:.2f} | {c['finest_time_s']:.2f} | "
              f"{c['per_pixel_vs_64']:.2f} | {c['mean_deg']:.2f} |")
    if out["scaling"] and "loglog_slope" in out["scaling"][0]:
        print(f"\nlog-log slope of time against pixels: {out['scaling'][0]['loglog_slope']:.2f}"
              " (1 is linear)")
    print(f"\nwrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
