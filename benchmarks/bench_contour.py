"""Occluding-contour refinement: sub-pixel accuracy against exact contours, baselines, speed.

* The issue's targets: anti-aliased Wolff spheres (radius 80 px in 200 x 200), frontal light and
  light at 90 degrees to the viewer, noise-free and with 0.5% noise, started from a threshold
  mask: median distance of the trusted refined points to the true circle (goals <= 0.1 px and
  <= 0.15 px), beside the half-maximum iso-contour (skimage's marching squares) and Canny's edges
  (OpenCV, on the 8-bit image), both measured on the lit half.
* Cylinders (radius 20 and 40 px) under three lights, with noise and with a Gaussian blur
  (sigma 1 px, refined with and without the PSF modelled): distance to the true lines, and the
  fitted radius of curvature against the cylinder's.
* DiLiGenT shapes (ground-truth normals, ../shared/data/diligent_normals) shaded with Wolff's
  model, started from the mask eroded by 2 px: the renderer's contour is the mask's pixel
  boundary (no sub-pixel truth), so the distance reported is to that staircase.
* The real DiLiGenT ball photographed under its most lateral light: distance of the refined
  points to the circle fitted to DiLiGenT's mask, and the fitted radius against the circle's.
* Speed: a 1000-point contour (a sphere of radius 160 px) from two starts (one pass, and a
  second pass for a start 7 px off), best of 3, against the half-maximum iso-contour and
  Canny on the same image in the same run.

Prints tables and writes ``benchmarks/results/contour.json``.

    python benchmarks/bench_contour.py [--quick] [--out FILE]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _meta import data_dir, metadata, write_json  # noqa: E402

import datasets_synth as ds  # noqa: E402
from reflectance import Lambert, Wolff  # noqa: E402
from sfs import refine_occluding_contour  # noqa: E402

FRONTAL = np.array([0.0, 0.0, 1.0])
SIDE = np.array([-1.0, 0.0, 0.0])
OBLIQUE45 = np.array([-np.sqrt(0.5), 0.0, np.sqrt(0.5)])


def _noisy(img, level, seed):
    if not level:
        return img
    rng = np.random.default_rng(seed)
    return img + level * img.max() * rng.standard_normal(img.shape)


def _iso_points(img, level):
    from skimage.measure import find_contours

    return np.concatenate([c[:, ::-1] for c in find_contours(img, level)])


def _canny_points(img):
    import cv2

    g = np.clip(img / img.max() * 255, 0, 255).astype(np.uint8)
    e = cv2.Canny(g, 50, 150)
    ys, xs = np.nonzero(e)
    return np.stack([xs, ys], -1).astype(float)


def _lit_half(points, c, light):
    d = points - c
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    lxy = np.array([light[0], -light[1]])  # camera y up -> image y down
    if np.linalg.norm(lxy) < 1e-9:
        return np.ones(len(points), bool)
    return d @ (lxy / np.linalg.norm(lxy)) > 0.2


def spheres(out, quick):
    H, R = 200, 80.0
    c = np.array([(H - 1) / 2] * 2)
    for lname, L in (("frontal", FRONTAL), ("90 deg", SIDE)):
        img0 = ds.render(ds.sphere((H, H), R), Wolff(), L).images[0]
        for noise in (0.0, 0.005):
            img = _noisy(img0, noise, 11)
            coarse = img > 0.2 * img0.max()

            def dist(p, c=c, R=R):
                return np.abs(np.hypot(*(p - c).T) - R)

            res = refine_occluding_contour(img, coarse, model=Wolff(), light=L)
            lam = refine_occluding_contour(img, coarse, model=Lambert(), light=L)
            row = dict(scene="sphere r=80", light=lname, noise=noise,
                       refined_px=float(np.median(dist(res.points))),
                       refined_lambert_px=float(np.median(dist(lam.points))),
                       points=len(res.points), profiles=res.profiles,
                       radius_px=float(np.median(res.radius)), time_s=res.time)
            for level in (0.1, 0.5):
                p = _iso_points(img, level * img0.max())
                p = p[(dist(p) < 20) & _lit_half(p, c, L)]
                row[f"iso_{int(level * 100)}pct_px"] = float(np.median(dist(p)))
            p = _canny_points(img)
            p = p[(dist(p) < 20) & _lit_half(p, c, L)]
            row["canny_px"] = float(np.median(dist(p)))
            out.append(row)
            print(" | ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                             for k, v in row.items()), file=sys.stderr)


def cylinders(out, quick):
    from scipy.ndimage import gaussian_filter

    h, w = 64, 200
    cx = (w - 1) / 2
    xx = np.arange(w)[None, :].repeat(h, 0)
    radii = (40.0,) if quick else (20.0, 40.0)
    lights = {"frontal": FRONTAL, "45 deg": OBLIQUE45, "90 deg": SIDE}
    for r in radii:
        scene = ds.cylinder((h, w), r)
        for lname, L in lights.items():
            img0 = ds.render(scene, Wolff(), L).images[0]
            coarse = np.abs(xx - cx) < r - 2
            for cond in ("clean", "noise 0.5%", "blur 1 px", "blur 1 px, psf modelled"):
                img = img0
                psf = None
                if cond.startswith("noise"):
                    img = _noisy(img0, 0.005, 5)
                if cond.startswith("blur"):
                    img = gaussian_filter(img0, 1.0)
                    psf = 1.0 if "psf" in cond else None
                res = refine_occluding_contour(img, coarse, model=Wolff(), light=L, psf=psf)
                d = np.abs(np.abs(res.points[:, 0] - cx) - r) if len(res.points) else np.nan
                row = dict(scene=f"cylinder r={r:g}", light=lname, condition=cond,
                           refined_px=float(np.median(d)), points=len(res.points),
                           profiles=res.profiles,
                           radius_px=float(np.median(res.radius)) if len(res.points) else None,
                           time_s=res.time)
                out.append(row)
                print(" | ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                 for k, v in row.items()), file=sys.stderr)


def diligent(out, quick):
    from scipy.ndimage import binary_erosion
    from scipy.spatial import cKDTree

    root = data_dir() / "diligent_normals"
    for obj in (("cat",) if quick else ("cat", "pot1", "bear")):
        d = np.load(root / f"{obj}.npz")
        m = d["mask"] > 0
        scene = ds.from_normals(d["normal"].astype(float), m)
        truth = np.concatenate(scene.contour())
        tree = cKDTree(truth)
        for lname, L in (("frontal", FRONTAL), ("45 deg", OBLIQUE45)):
            img0 = ds.render(scene, Wolff(), L).images[0]
            for noise in (0.0, 0.005):
                img = _noisy(img0, noise, 3)
                coarse = binary_erosion(m, iterations=2)  # a segmentation 2 px inside
                res = refine_occluding_contour(img, coarse, model=Wolff(), light=L)
                dist = tree.query(res.points)[0] if len(res.points) else np.array([np.nan])
                cdist = tree.query(_iso_points(coarse.astype(float), 0.5))[0]
                row = dict(scene=f"diligent/{obj}", light=lname, noise=noise,
                           refined_px=float(np.median(dist)),
                           start_px=float(np.median(cdist)), points=len(res.points),
                           profiles=res.profiles, time_s=res.time)
                out.append(row)
                print(" | ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                 for k, v in row.items()), file=sys.stderr)


def ball(out):
    from sfs.io import _imread

    root = data_dir() / "diligent_native" / "ballPNG"
    L = np.loadtxt(root / "light_directions.txt")
    inten = np.loadtxt(root / "light_intensities.txt")
    k = int(np.argmax(np.hypot(L[:, 0], L[:, 1])))
    img = (_imread(root / f"{k + 1:03d}.png") / inten[k]).mean(-1)
    mask = _imread(root / "mask.png")
    mask = (mask.max(-1) if mask.ndim == 3 else mask) > 0
    pts = _iso_points(np.pad(mask, 1).astype(float), 0.5) - 1
    A = np.c_[2 * pts, np.ones(len(pts))]
    cx, cy, c0 = np.linalg.lstsq(A, (pts ** 2).sum(1), rcond=None)[0]
    r = float(np.sqrt(c0 + cx ** 2 + cy ** 2))
    for name in ("lambert", "wolff"):
        res = refine_occluding_contour(img, mask, model=name, light=L[k])
        d = np.hypot(res.points[:, 0] - cx, res.points[:, 1] - cy) - r
        row = dict(scene="DiLiGenT ball (photograph)", light=f"#{k + 1}, "
                   f"{np.degrees(np.arccos(L[k, 2])):.0f} deg", model=name,
                   median_abs_px=float(np.median(np.abs(d))), median_signed_px=float(np.median(d)),
                   mask_circle_radius_px=r, fitted_radius_px=float(np.median(res.radius)),
                   points=len(res.points), profiles=res.profiles, time_s=res.time)
        out.append(row)
        print(" | ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                         for k, v in row.items()), file=sys.stderr)


def speed(out):
    H, R = 400, 160.0
    img = ds.render(ds.sphere((H, H), R), Wolff(), FRONTAL).images[0]
    yy, xx = np.mgrid[:H, :H]
    starts = {"segmentation 2 px inside": np.hypot(xx - (H - 1) / 2, yy - (H - 1) / 2) < R - 2,
              "threshold 20% (7 px inside)": img > 0.2 * img.max()}

    def best(f, n=3):
        ts = []
        for _ in range(n):
            t = time.perf_counter()
            r = f()
            ts.append(time.perf_counter() - t)
        return min(ts), r

    t_iso, _ = best(lambda: _iso_points(img, 0.5 * img.max()))
    t_canny, _ = best(lambda: _canny_points(img))
    for start, coarse in starts.items():
        t_ref, res = best(lambda c=coarse: refine_occluding_contour(img, c, model=Wolff(),
                                                                    light=FRONTAL))
        row = dict(start=start, points=res.profiles, refine_s=t_ref, iso_contour_s=t_iso,
                   canny_s=t_canny, ratio_to_iso=t_ref / t_iso, ratio_to_canny=t_ref / t_canny,
                   refits=[h["profiles"] for h in res.history])
        out.append(row)
        print(" | ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                         for k, v in row.items()), file=sys.stderr)


def _table(rows, cols):
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(f"{r[c]:.3f}" if isinstance(r.get(c), float) else str(r.get(c, ""))
                                for c in cols) + " |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer cases")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    out: dict = {"metadata": metadata(seed=None), "spheres": [], "cylinders": [],
                 "diligent": [], "ball": [], "speed": []}
    spheres(out["spheres"], args.quick)
    cylinders(out["cylinders"], args.quick)
    diligent(out["diligent"], args.quick)
    ball(out["ball"])
    speed(out["speed"])
    path = write_json("contour", out, args.out)
    _table(out["spheres"], ["scene", "light", "noise", "refined_px", "refined_lambert_px",
                            "iso_10pct_px", "iso_50pct_px", "canny_px", "radius_px", "points",
                            "time_s"])
    print()
    _table(out["cylinders"], ["scene", "light", "condition", "refined_px", "radius_px", "points"])
    print()
    _table(out["diligent"], ["scene", "light", "noise", "refined_px", "start_px", "points"])
    print()
    _table(out["ball"], ["scene", "light", "model", "median_abs_px", "median_signed_px",
                         "mask_circle_radius_px", "fitted_radius_px", "points"])
    print()
    _table(out["speed"], ["start", "points", "refits", "refine_s", "iso_contour_s", "canny_s",
                          "ratio_to_iso", "ratio_to_canny"])
    print(f"\nwrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
