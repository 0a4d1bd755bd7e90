"""Shape from shading: accuracy per scene, model and method, and time against image size.

* Spheres (radius 60 px in 160 x 160, oblique light, known mask) rendered with Lambert, Wolff
  and Oren-Nayar, each solved with every model (the model matters), noise-free and with 1%
  noise; the Horn (1990) and Tsai-Shah (1994) baselines on the Lambert sphere.
  Goals: Lambert <= 2 degrees in <= 30 s; Wolff solved with Wolff <= 2 degrees.
* The classic vase (Zhang et al. 1999) under frontal light, occluding contour from the renderer:
  without and with the silhouette's depth known (goal <= 5 degrees).
* DiLiGenT ground-truth normals (../shared/data/diligent_normals, half resolution) shaded with
  Lambert and Wolff at two lights, noise-free and with 1% noise, solved with the true model;
  the baselines beside the variational method for Lambert.
* The synthetic perspective bunny of Quéau's SfS toolbox (../shared/data/queau_sfs), frontal
  light, its own image, at half resolution.
* Time against image size from 64^2 to 512^2 (a Lambert sphere filling 3/4 of the image).

Mean angular error of the normals over the mask, degrees. Prints tables and writes
``benchmarks/results/sfs.json``.

    python benchmarks/bench_sfs.py [--quick] [--max-size 512] [--out FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _meta import data_dir, metadata, write_json  # noqa: E402

import datasets_synth as ds  # noqa: E402
from reflectance import get_model  # noqa: E402
from sfs import angular_error, shape_from_shading  # noqa: E402
from sfs.shape_from_shading import _boundary_pixels  # noqa: E402

OBLIQUE = np.array([0.5, 0.3, 0.81]) / np.linalg.norm([0.5, 0.3, 0.81])
MODELS = {"lambert": get_model("lambert"), "wolff": get_model("wolff", n=1.5),
          "oren_nayar": get_model("oren_nayar", sigma=0.3)}


def _err(normals, truth, mask) -> float:
    e = angular_error(normals, truth, mask)
    return float(np.nanmean(e[mask]))


def _noisy(img, level, seed):
    if not level:
        return img
    rng = np.random.default_rng(seed)
    return np.clip(img + level * img.max() * rng.standard_normal(img.shape), 0, None)


def _row(table, **kw):
    table.append(kw)
    print(" | ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in kw.items()), file=sys.stderr)


def _half(normals, mask):
    h, w = mask.shape[0] // 2 * 2, mask.shape[1] // 2 * 2
    n = normals[:h, :w].reshape(h // 2, 2, w // 2, 2, 3).sum(axis=(1, 3))
    m = mask[:h, :w].reshape(h // 2, 2, w // 2, 2).all(axis=(1, 3))
    nrm = np.linalg.norm(n, axis=-1, keepdims=True)
    return np.where(m[..., None], n / np.where(nrm > 0, nrm, 1), 0.0), m


def spheres(out, quick):
    lights = {"oblique": OBLIQUE}
    for rname, rmodel in MODELS.items():
        b = ds.render(ds.sphere((160, 160), 60), rmodel, OBLIQUE)
        for noise in ((0.0,) if quick else (0.0, 0.01)):
            img = _noisy(b.images[0], noise, 1)
            for sname, smodel in MODELS.items():
                if quick and sname != rname and sname != "lambert":
                    continue
                # the true model with its albedo known; another model with its scale estimated
                alb = None if sname == rname else "estimate"
                r = shape_from_shading(img, lights["oblique"], model=smodel, mask=b.mask,
                                       albedo=alb)
                _row(out, scene="sphere", rendered=rname, solved=sname, method="variational",
                     noise=noise, albedo="known" if alb is None else "estimated",
                     mean_deg=_err(r.normals, b.normals, b.mask), time_s=r.time,
                     iterations=r.iterations, success=r.success)
            if rname == "lambert":
                for method in ("horn", "tsai_shah"):
                    r = shape_from_shading(img, OBLIQUE, model="lambert", mask=b.mask,
                                           method=method, max_iter=3000)
                    _row(out, scene="sphere", rendered=rname, solved="lambert", method=method,
                         noise=noise, albedo="known",
                         mean_deg=_err(r.normals, b.normals, b.mask), time_s=r.time,
                         iterations=r.iterations, success=r.success)
        # the flat start: the data and boundary terms, not the balloon, make the shape
        if rname == "lambert":
            r = shape_from_shading(b.images[0], OBLIQUE, model="lambert", mask=b.mask,
                                   init="flat")
            _row(out, scene="sphere (flat start)", rendered=rname, solved="lambert",
                 method="variational", noise=0.0, albedo="known",
                 mean_deg=_err(r.normals, b.normals, b.mask), time_s=r.time,
                 iterations=r.iterations, success=r.success)


def vase(out):
    b = ds.render(ds.vase((160, 128)), "lambert", [0, 0, 1])
    dp = np.where(_boundary_pixels(b.mask), b.depth, np.nan)
    for known in (False, True):
        r = shape_from_shading(b.images[0], [0, 0, 1], model="lambert", mask=b.mask,
                               boundary=b.contour,
                               depth_prior=(dp, 1.0) if known else None)
        _row(out, scene="vase", rendered="lambert", solved="lambert", method="variational",
             noise=0.0, albedo="known", boundary_depth=known,
             mean_deg=_err(r.normals, b.normals, b.mask), time_s=r.time,
             iterations=r.iterations, success=r.success)


def diligent(out, quick):
    root = data_dir() / "diligent_normals"
    objects = ("cat",) if quick else ("cat", "pot1", "bear")
    lights = {"oblique": OBLIQUE, "frontal": np.array([0.0, 0.0, 1.0])}
    for obj in objects:
        d = np.load(root / f"{obj}.npz")
        n, m = _half(d["normal"].astype(float), d["mask"] > 0)
        scene = ds.from_normals(n, mask=m)
        for lname, L in lights.items():
            for rname in (("lambert",) if quick else ("lambert", "wolff")):
                b = ds.render(scene, MODELS[rname], L)
                for noise in ((0.0,) if quick else (0.0, 0.01)):
                    img = _noisy(b.images[0], noise, 2)
                    methods = ("variational", "horn", "tsai_shah") \
                        if rname == "lambert" and not noise else ("variational",)
                    for method in methods:
                        r = shape_from_shading(img, L, model=MODELS[rname], mask=b.mask,
                                               method=method,
                                               max_iter=1000 if method != "variational"
                                               else 100)
                        _row(out, scene=f"diligent/{obj}", light=lname, rendered=rname,
                             solved=rname, method=method, noise=noise, albedo="known",
                             mean_deg=_err(r.normals, b.normals, b.mask), time_s=r.time,
                             iterations=r.iterations, success=r.success)


def bunny(out):
    d = np.load(data_dir() / "queau_sfs" / "bunny_perspective.npz")
    K = d["K_matlab"].astype(float).copy()
    K[0, 2] -= 1  # PROVENANCE: 1-based principal point
    K[1, 2] -= 1
    depth = d["depth"].astype(float)
    mask = d["mask"] > 0
    # half resolution: 2 x 2 means, K of the coarser grid
    h, w = mask.shape[0] // 2 * 2, mask.shape[1] // 2 * 2
    m2 = mask[:h, :w].reshape(h // 2, 2, w // 2, 2).all(axis=(1, 3))
    dep2 = np.where(m2, np.nan_to_num(depth[:h, :w]).reshape(h // 2, 2, w // 2, 2)
                    .mean(axis=(1, 3)), np.nan)
    img2 = d["image"].astype(float)[:h, :w].reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3))
    K2 = np.array([[0.5, 0, -0.25], [0, 0.5, -0.25], [0, 0, 1]]) @ K
    scene = ds.from_depth(dep2, mask=m2, K=K2)
    b = ds.render(scene, "lambert", [0, 0, 1], camera=K2)
    given = np.where(b.mask, img2, 0.0)
    # PROVENANCE: a least-squares fit I = a.n gives a frontal light and albedo 0.639, i.e. a
    # scale 0.639 pi on this library's Lambert radiance (albedo / pi) cos(theta_i)
    for which, img, alb in (("given image", given, "estimate"),
                            ("given image", given, 0.639 * np.pi),
                            ("re-rendered", b.images[0], None)):
        r = shape_from_shading(img, [0, 0, 1], model="lambert", mask=b.mask, K=K2, albedo=alb)
        dd, g = r.depth[b.mask], b.depth[b.mask]
        s = np.median(g / dd)
        _row(out, scene=f"bunny ({which})", light="frontal", rendered="lambert", solved="lambert",
             method="variational", noise=0.0,
             albedo="estimated" if isinstance(alb, str) else "known",
             mean_deg=_err(r.normals, b.normals, b.mask),
             depth_rel_err=float(np.mean(np.abs(s * dd - g)) / np.mean(g)), time_s=r.time,
             iterations=r.iterations, success=r.success)


def scaling(out, max_size):
    size = 64
    while size <= max_size:
        b = ds.render(ds.sphere((size, size), 0.375 * size), "lambert", OBLIQUE)
        r = shape_from_shading(b.images[0], OBLIQUE, model="lambert", mask=b.mask)
        _row(out, size=size, pixels=int(b.mask.sum()), levels=len(r.levels),
             iterations=r.iterations, time_s=r.time,
             mean_deg=_err(r.normals, b.normals, b.mask))
        size *= 2


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer cases (about a minute)")
    ap.add_argument("--max-size", type=int, default=512)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    out: dict = {"metadata": metadata(seed=1), "cases": [], "scaling": []}
    spheres(out["cases"], args.quick)
    vase(out["cases"])
    diligent(out["cases"], args.quick)
    if not args.quick:
        bunny(out["cases"])
    scaling(out["scaling"], 256 if args.quick else args.max_size)
    path = write_json("sfs", out, args.out)

    print("| scene | light | rendered | solved | method | noise | albedo | mean error (deg) | "
          "time (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c in out["cases"]:
        extra = " (boundary depth known)" if c.get("boundary_depth") else ""
        print(f"| {c['scene']}{extra} | {c.get('light', 'oblique')} | {c['rendered']} | "
              f"{c['solved']} | {c['method']} | {c['noise']:.0%} | {c['albedo']} | "
              f"{c['mean_deg']:.2f} | {c['time_s']:.1f} |")
    print("\n| size | pixels | levels | iterations | time (s) | mean error (deg) |")
    print("|---|---|---|---|---|---|")
    for c in out["scaling"]:
        print(f"| {c['size']}^2 | {c['pixels']} | {c['levels']} | {c['iterations']} | "
              f"{c['time_s']:.2f} | {c['mean_deg']:.2f} |")
    print(f"\nwrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
