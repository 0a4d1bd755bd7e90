"""Photometric stereo: accuracy on DiLiGenT shapes and the real ball, and least-squares speed.

* Speed: ``method="lstsq"`` on 96 x 512 x 612 against one bare pseudo-inverse GEMM on the same
  pixels, measured in the same run (goal: within 1.5x).
* Real photographs: the DiLiGenT ball (96 images) with every linear method.
* Model-based: DiLiGenT ground-truth normal maps rendered with Lambert, Wolff (n = 1.5, p = 0.95)
  and Oren-Nayar (sigma = 0.3) under the ball's 96 lights, clean and with 1% noise; methods
  lstsq, robust, l1 and the model-based solver with the true model.

* Memory beside time: the speed check's call also records its peak of NumPy allocations
  (``tracemalloc``), against the input's size.
* ``--memory``: peak resident memory at 2048 x 2048 x 24 float32 (a Lambertian sphere filling
  the frame, 1% noise), for ``"robust"`` and ``"lstsq"``, each solve and then its first
  ``PSResult.residual``, each method in a fresh subprocess. No real data needed.
  ``--baseline DIR`` runs the same subprocesses on the package in ``DIR`` (another checkout)
  too, in the same run, for the ratios.

Peak memory is the subprocess's peak resident set during the call (Linux: the peak is reset
through ``/proc/self/clear_refs`` once the inputs are loaded and the solver warmed up on a
small window), less its resident set just before it; ``tracemalloc_peak`` is the peak of the
NumPy allocations traced during the same call. Both are given as multiples of the input's size.

The accuracy cases are those of ``sfs bench --suite ps`` (``sfs/bench/ps.py``); this script
adds the speed and memory checks. Prints a table and writes ``benchmarks/results/ps.json``
(``ps_memory.json`` with ``--memory``). Needs ../shared/data (or $SFS_DATA), except
``--memory``.

    python benchmarks/bench_ps.py [--objects ball,cat,...] [--stride 1] [--no-noise] [--out FILE]
    python benchmarks/bench_ps.py --memory [--size 2048] [--lights 24] [--baseline DIR]
    python benchmarks/bench_ps.py --models [--stride 1]   (writes ps_models.json)

``--models``: the real ball with the physical models (robust Lambert, Wolff, Wolff with fitted
n, Wolff + GGX with fitted n and roughness under DiLiGenT's K), and the speed of model-based PS
on 44k pixels x 96 lights (the cat's normals rendered with each model) against robust Lambert.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _meta import best_of, data_dir, metadata, reset_peak_rss, rss, run_rows, write_json  # noqa: E402

import datasets_synth as ds  # noqa: E402
from sfs import error_summary, photometric_stereo, read_diligent  # noqa: E402
from sfs.bench.ps import real_cases, real_model_options  # noqa: E402

MiB = 2**20




def _measured(fn) -> dict:
    """Run ``fn()``: its time, peak resident set above the start, and traced NumPy peak."""
    gc.collect()
    reset = reset_peak_rss()
    before, _ = rss()
    tracemalloc.start()
    t0 = time.perf_counter()
    value = fn()
    dt = time.perf_counter() - t0
    _, traced = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    _, peak = rss()
    if peak is None or not reset:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return {"time_s": dt, "rss_before": before, "peak_rss": peak, "peak_delta": peak - before,
            "tracemalloc_peak": traced, "peak_reset": reset, "value": value}


def _child(path: str, method: str) -> int:
    """In a fresh process: one solve on the saved stack, then its residual; prints JSON."""
    d = np.load(path)
    imgs, lights, mask = d["images"], d["lights"], d["mask"]
    win = np.s_[:, :64, :64]
    r = photometric_stereo(imgs[win], lights, None, method=method)  # imports, first call
    _ = r.residual
    del r
    solve = _measured(lambda: photometric_stereo(imgs, lights, mask, method=method))
    res = solve.pop("value")
    residual = _measured(lambda: res.residual)
    residual.pop("value")
    print(json.dumps({"solve": solve, "residual": residual, "valid": int(res.valid.sum()),
                      "pixels": int(mask.sum()), "input_bytes": imgs.nbytes}))
    return 0


def _stack(size: int, k: int, seed: int = 0):
    """A Lambertian sphere filling a size x size frame under k lights, float32, 1% noise."""
    lights = ds.hemisphere(k).directions
    c = (size - 1) / 2
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    u, v = (x - c) / (size / 2), (c - y) / (size / 2)
    rr = u * u + v * v
    mask = rr < 1
    nz = np.sqrt(np.clip(1 - rr, 0, None))
    rng = np.random.default_rng(seed)
    imgs = np.empty((k, size, size), np.float32)
    for i, (lx, ly, lz) in enumerate(lights.astype(np.float32)):  # one light at a time
        shade = np.maximum(u * lx + v * ly + nz * lz, 0) * np.float32(0.7 / np.pi)
        imgs[i] = np.where(mask, shade, 0) + rng.normal(0, 0.01 * 0.7 / np.pi, shade.shape)
    return imgs, lights, mask


def memory(size: int, k: int, methods, baseline: str | None) -> list[dict]:
    """Peak memory of each method's solve and first residual, each in a fresh subprocess."""
    imgs, lights, mask = _stack(size, k)
    rows = []
    trees = [("this", None)] + ([("baseline", str(Path(baseline).resolve()))] if baseline
                                else [])
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "stack.npz")
        np.savez(path, images=imgs, lights=lights, mask=mask)
        del imgs
        for tree, root in trees:
            env = dict(os.environ)
            if root:
                env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
            for method in methods:
                proc = subprocess.run([sys.executable, __file__, "--child", path, method],
                                      capture_output=True, text=True, env=env, cwd=root)
                if proc.returncode:
                    print(proc.stderr, file=sys.stderr)
                    raise SystemExit(f"{tree} {method}: the subprocess failed")
                r = json.loads(proc.stdout.strip().splitlines()[-1])
                inp = r["input_bytes"]
                for part in ("solve", "residual"):
                    m = r[part]
                    rows.append({"tree": tree, "method": method, "part": part, "size": size,
                                 "lights": k, "dtype": "float32", "pixels": r["pixels"],
                                 "valid": r["valid"], "input_mib": inp / MiB,
                                 "time_s": m["time_s"], "peak_rss_mib": m["peak_rss"] / MiB,
                                 "peak_delta_mib": m["peak_delta"] / MiB,
                                 "peak_rss_per_input": m["peak_rss"] / inp,
                                 "peak_delta_per_input": m["peak_delta"] / inp,
                                 "tracemalloc_peak_mib": m["tracemalloc_peak"] / MiB,
                                 "peak_reset": m["peak_reset"]})
                    print(f"{tree} {method} {part}: {m['time_s']:.1f} s, peak RSS "
                          f"{m['peak_rss'] / MiB:.0f} MiB (+{m['peak_delta'] / MiB:.0f}), "
                          f"traced {m['tracemalloc_peak'] / MiB:.0f} MiB; input "
                          f"{inp / MiB:.0f} MiB", file=sys.stderr, flush=True)
    for row in rows:
        base = next((b for b in rows if b["tree"] == "baseline" and b["method"] ==
                     row["method"] and b["part"] == row["part"]), None)
        if base is not None and row["tree"] == "this":
            row["peak_delta_vs_baseline"] = row["peak_delta_mib"] / base["peak_delta_mib"]
            row["time_vs_baseline"] = row["time_s"] / base["time_s"]
    return rows


def _print_memory(rows):
    print("\n| tree | method | part | time (s) | peak RSS (MiB) | peak +MiB | + / input | "
          "traced (MiB) |\n|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['tree']} | {r['method']} | {r['part']} | {r['time_s']:.1f} | "
              f"{r['peak_rss_mib']:.0f} | {r['peak_delta_mib']:.0f} | "
              f"{r['peak_delta_per_input']:.2f} | {r['tracemalloc_peak_mib']:.0f} |")


def model_rows(data, stride: int) -> list[dict]:
    """The real ball with the physical models (robust Lambert beside them, same run): Wolff,
    and Wolff + GGX with the fitted n and roughness under the DiLiGenT camera's K."""
    from reflectance import Wolff, WolffGGX

    ball = read_diligent(data / "diligent_native" / "ballPNG", color="gray")
    K = np.load(data / "diligent_normals" / "cat.npz")["K"]  # DiLiGenT's one camera
    m = np.zeros_like(ball.mask)
    m[::stride, ::stride] = ball.mask[::stride, ::stride]
    real = real_model_options(K)
    runs = [("robust (Lambert)", dict(method="robust")),
            ("robust (Lambert), ambient", dict(method="robust", ambient="estimate")),
            ("model wolff n=1.5", dict(model=Wolff(n=1.5))),
            ("model wolff fit n", dict(model=Wolff(n=1.5), fit=("n",))),
            ("model wolff fit n, K, ambient", dict(model=Wolff(n=1.5), fit=("n",), K=K,
                                                   ambient="estimate")),
            ("model wolff-ggx fit n,roughness, K", dict(model=WolffGGX(n=1.5, roughness=0.3),
                                                        fit=("n", "roughness"), K=K)),
            ("model wolff-ggx fit n,roughness, K, ambient (real recipe)", real)]
    rows = []
    for label, kw in runs:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # at_bound is in the row
            got = _measured(lambda kw=kw: photometric_stereo(ball.images, ball.light_directions,
                                                             m, **kw))
        res = got.pop("value")
        err = error_summary(res.normals, ball.normals, m)
        rows.append({"method": label, "stride": stride, "pixels": int(m.sum()),
                     "mean_angular_error_deg": err["mean_angular_error_deg"],
                     "median_angular_error_deg": err["median_angular_error_deg"],
                     "params": res.params, "at_bound": list(res.at_bound),
                     "time_s": got["time_s"], "peak_rss_delta_mib": got["peak_delta"] / MiB})
        print(f"ball {label}: {rows[-1]['mean_angular_error_deg']:.3f} / "
              f"{rows[-1]['median_angular_error_deg']:.3f} deg, {res.params}, "
              f"{got['time_s']:.1f} s", file=sys.stderr)
    return rows


def model_speed(data) -> list[dict]:
    """Model-based PS on the DiLiGenT cat's normals (44k pixels) under the ball's 96 lights,
    float64, against robust Lambert in the same run (time ratio, peak memory)."""
    from reflectance import OrenNayar, Wolff, WolffGGX

    d = np.load(data / "diligent_normals" / "cat.npz")
    n, m = d["normal"].astype(np.float64), d["mask"] > 0
    L = ds.read_lights(data / "diligent_native" / "ballPNG").directions
    rows, base = [], None
    for label, model, kw in (("robust (Lambert)", "lambert", dict(method="robust")),
                             ("wolff", Wolff(n=1.5), {}), ("oren-nayar", OrenNayar(sigma=0.3), {}),
                             ("wolff-ggx", WolffGGX(roughness=0.3, specular=0.5), {})):
        b = ds.render(ds.from_normals(n, m), model, L)
        kw = kw or dict(model=model)
        got = _measured(lambda b=b, kw=kw: photometric_stereo(b.images, L, m, **kw))
        res = got.pop("value")
        err = error_summary(res.normals, n, m & res.valid)
        base = got["time_s"] if base is None else base
        rows.append({"model": label, "pixels": int(m.sum()), "lights": len(L),
                     "time_s": got["time_s"], "ratio_to_robust": got["time_s"] / base,
                     "peak_rss_delta_mib": got["peak_delta"] / MiB,
                     "mean_angular_error_deg": err["mean_angular_error_deg"],
                     "iterations": res.iterations})
        print(f"speed {label}: {got['time_s']:.1f} s ({got['time_s'] / base:.1f}x robust), "
              f"{err['mean_angular_error_deg']:.4f} deg", file=sys.stderr)
    return rows


def rendered_specular(data, objects=("cat", "pot1")) -> list[dict]:
    """DiLiGenT ground-truth depth (perspective, their K) rendered with Wolff + GGX under the
    ball's 96 lights with cast shadows and 1% noise; robust Lambert beside the model-based fit
    with the true family (n and roughness fitted), with the true parameters, and with the real
    captures' settings (:func:`sfs.bench.ps.real_model_options`: the same fit with ambient
    offsets estimated, which a render has none of)."""
    from reflectance import WolffGGX

    L = ds.read_lights(data / "diligent_native" / "ballPNG").directions
    rows = []
    for obj in objects:
        d = np.load(data / "diligent_normals" / f"{obj}.npz")
        K, m = d["K"], d["mask"] > 0
        scene = ds.from_depth(np.where(m, d["depth_gt"].astype(np.float64), np.nan), m, K=K)
        for rough in (0.2, 0.4):
            for spec in (0.3, 1.0):
                truth = WolffGGX(n=1.5, roughness=rough, specular=spec)
                b = ds.render(scene, truth, L, camera=K, shadows="cast", noise=0.01, rng=0)
                runs = (("robust (Lambert)", dict(method="robust")),
                        ("wolff-ggx fit n,roughness", dict(model=WolffGGX(n=1.5, roughness=0.3),
                                                           fit=("n", "roughness"), K=K)),
                        ("wolff-ggx true parameters", dict(model=truth, K=K)),
                        ("real recipe (+ ambient)", real_model_options(K)))
                for label, kw in runs:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", RuntimeWarning)
                        got = _measured(lambda kw=kw, b=b: photometric_stereo(
                            b.images, L, b.mask, **kw))
                    res = got.pop("value")
                    err = error_summary(res.normals, b.normals, b.mask)
                    rows.append({"object": obj, "roughness": rough, "specular": spec,
                                 "noise": 0.01, "method": label, "pixels": int(b.mask.sum()),
                                 "valid": int((b.mask & res.valid).sum()),
                                 "mean_angular_error_deg": err["mean_angular_error_deg"],
                                 "median_angular_error_deg": err["median_angular_error_deg"],
                                 "params": res.params, "time_s": got["time_s"]})
                    print(f"{obj} roughness {rough} specular {spec} {label}: "
                          f"{err['mean_angular_error_deg']:.3f} / "
                          f"{err['median_angular_error_deg']:.3f} deg, {res.params}, "
                          f"{got['time_s']:.1f} s", file=sys.stderr)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="ball,cat,pot1")
    ap.add_argument("--stride", type=int, default=1, help="use every n-th pixel (speed)")
    ap.add_argument("--no-noise", action="store_true")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=None)
    ap.add_argument("--memory", action="store_true",
                    help="peak memory at 2048 x 2048 x 24 only (no real data needed)")
    ap.add_argument("--size", type=int, default=2048, help="--memory: image side")
    ap.add_argument("--lights", type=int, default=24, help="--memory: number of lights")
    ap.add_argument("--methods", default="robust,lstsq", help="--memory: methods")
    ap.add_argument("--baseline", default=None, metavar="DIR",
                    help="--memory: also measure the package of another checkout")
    ap.add_argument("--models", action="store_true",
                    help="only the physical models: the real ball (fitted parameters, K), "
                    "model-based speed on 44k pixels x 96 lights, and cat/pot1 rendered with "
                    "Wolff + GGX and cast shadows")
    ap.add_argument("--child", nargs=2, metavar=("NPZ", "METHOD"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return _child(*args.child)
    if args.memory:
        rows = memory(args.size, args.lights, args.methods.split(","), args.baseline)
        _print_memory(rows)
        path = write_json("ps_memory", {"metadata": metadata(0), "memory": rows}, args.out)
        print(f"wrote {path}", file=sys.stderr)
        return 0
    data = data_dir()
    if args.models:
        out = {"metadata": metadata(0), "real_ball_models": model_rows(data, args.stride),
               "model_speed": model_speed(data), "rendered_specular": rendered_specular(data)}
        print("\n| real ball | mean (deg) | median (deg) | params | time (s) |\n"
              "|---|---|---|---|---|")
        for r in out["real_ball_models"]:
            print(f"| {r['method']} | {r['mean_angular_error_deg']:.3f} | "
                  f"{r['median_angular_error_deg']:.3f} | {r['params']} | {r['time_s']:.1f} |")
        print("\n| 44k px x 96 lights | time (s) | x robust | peak RSS (MiB) |\n|---|---|---|---|")
        for r in out["model_speed"]:
            print(f"| {r['model']} | {r['time_s']:.1f} | {r['ratio_to_robust']:.1f} | "
                  f"{r['peak_rss_delta_mib']:.0f} |")
        print("\n| rendered (cast shadows, 1% noise) | roughness | specular | method | mean (deg) "
              "| median (deg) | params |\n|---|---|---|---|---|---|---|")
        for r in out["rendered_specular"]:
            print(f"| {r['object']} | {r['roughness']:g} | {r['specular']:g} | {r['method']} | "
                  f"{r['mean_angular_error_deg']:.3f} | {r['median_angular_error_deg']:.3f} | "
                  f"{r['params']} |")
        path = write_json("ps_models", out, args.out)
        print(f"wrote {path}", file=sys.stderr)
        return 0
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
    mem = _measured(lambda: photometric_stereo(imgs, L, full, method="lstsq"))
    out["speed"] = {"lstsq_ms": 1e3 * t, "bare_gemm_ms": 1e3 * bare, "ratio": t / bare,
                    "goal": 1.5, "shape": [96, 512, 612], "input_mib": imgs.nbytes / MiB,
                    "lstsq_tracemalloc_peak_mib": mem["tracemalloc_peak"] / MiB,
                    "lstsq_peak_rss_delta_mib": mem["peak_delta"] / MiB}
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
          f"(ratio {sp['ratio']:.2f}); NumPy peak {sp['lstsq_tracemalloc_peak_mib']:.0f} MiB for "
          f"an input of {sp['input_mib']:.0f} MiB")
    path = write_json("ps", out, args.out)
    print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
