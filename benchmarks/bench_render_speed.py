"""Speed of ``datasets_synth.render``: 96 lights at 512 x 612 against bare numpy shading.

The baseline is bare numpy Lambert shading of the same normals,
``np.maximum(np.einsum('hwc,kc->khw', N, L), 0) / pi``, measured in the same run; the goal
(issue 3) is Lambert rendering within 2x of it. The same shading as one BLAS product is a
stricter second baseline.
Other models, cast shadows and noise are timed beside. Writes
``benchmarks/results/render_speed.json``.

    python benchmarks/bench_render_speed.py [--repeats 3] [--out FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _meta import best_of, metadata, write_json  # noqa: E402

import datasets_synth as ds  # noqa: E402
from reflectance import Lambert, OrenNayar, Wolff  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    shape = (512, 612)
    scene = ds.sphere(shape, 200)
    lights = ds.hemisphere(96, intensity=np.linspace(0.8, 1.2, 96))
    normals = scene.surface(*np.meshgrid(np.arange(shape[1]), np.arange(shape[0])))[2]
    L = lights.directions * lights.intensities[:, None]

    def bare():
        return np.maximum(np.einsum("hwc,kc->khw", normals, L), 0) / np.pi

    flat = normals.reshape(-1, 3)

    def bare_blas():  # the same shading as one BLAS product, a stricter baseline
        return (np.maximum(L @ flat.T, 0) / np.pi).reshape((96,) + shape)

    cases = {
        "lambert": dict(model=Lambert()),
        "lambert, supersample=1": dict(model=Lambert(), supersample=1),
        "wolff": dict(model=Wolff(n=1.5, p=0.95)),
        "oren-nayar": dict(model=OrenNayar(sigma=0.3)),
        "lambert, 1% noise": dict(model=Lambert(), noise=0.01, rng=0),
        "lambert, cast shadows (peaks)": dict(model=Lambert(), shadows="cast",
                                              scene=ds.peaks(shape)),
    }
    rows = []
    for name, kw in cases.items():
        kw = dict(kw)
        sc = kw.pop("scene", scene)
        model = kw.pop("model")
        base1 = best_of(bare, args.repeats)
        t = best_of(lambda sc=sc, model=model, kw=kw: ds.render(sc, model, lights, **kw),
                    args.repeats)
        base = min(base1, best_of(bare, args.repeats))
        blas = best_of(bare_blas, args.repeats)
        goal = 2.0 if name == "lambert" else None
        rows.append({"case": name, "time_ms": 1e3 * t, "bare_ms": 1e3 * base,
                     "bare_blas_ms": 1e3 * blas, "ratio": t / base, "ratio_blas": t / blas,
                     "goal": goal, "meets_goal": None if goal is None else bool(t / base <= goal)})
        print(f"{name:<32} {1e3 * t:9.1f} ms   einsum {1e3 * base:7.1f} ms ({t / base:5.2f}x)   "
              f"BLAS {1e3 * blas:6.1f} ms ({t / blas:5.2f}x)", file=sys.stderr)
    print("\n| case (96 lights, 512 x 612) | time (ms) | bare einsum (ms) | ratio | "
          "bare BLAS (ms) | ratio |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['time_ms']:.0f} | {r['bare_ms']:.0f} | {r['ratio']:.2f} | "
              f"{r['bare_blas_ms']:.0f} | {r['ratio_blas']:.2f} |")
    path = write_json("render_speed", {"metadata": metadata(0), "shape": shape, "lights": 96,
                                       "results": rows}, args.out)
    print(f"\nwrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
