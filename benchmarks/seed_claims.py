"""Reproduce the seed's quantitative claims (Wolff 1994; docs/reflectance.md section 7, i-iii).

Prints the numbers and writes ``benchmarks/results/seed_claims.json``:

(i)   the angle below which Wolff's model (n = 1.7, p = 0.95, rho constant) agrees with Lambert's
      law within 5% for every (theta_i, theta_r) (the seed: about 50 degrees);
(ii)  a cylinder lit at 90 degrees to the viewer: where the brightness peaks (the seed: about 65
      degrees of orientation, about 10% of the radius in from the occluding contour);
(iii) light at 60 degrees to the viewer: the peak's orientation (the seed: near -50, Lambert -60);
plus Fig. 5's total diffuse albedo rho(p) for n = 1.7 and the model's energy check at p = 1.

    python benchmarks/seed_claims.py [--out FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _meta import metadata, write_json  # noqa: E402

from reflectance import Lambert, Wolff, fresnel  # noqa: E402
from reflectance.profiles import cylinder_maximum, lambert_validity_angle  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    seed = Wolff(n=1.7, p=0.95)
    res: dict = {"model": seed.to_dict()}

    a5 = np.degrees(lambert_validity_angle(seed, 0.05))
    a10 = np.degrees(lambert_validity_angle(seed, 0.10))
    res["i_lambert_validity_deg"] = {"tol_5pct": a5, "tol_10pct": a10, "seed": "about 50"}
    print(f"(i)   Lambert within 5% while theta_i, theta_r <= {a5:.1f} deg "
          f"(10%: {a10:.1f} deg)   [seed: about 50 deg]")

    m90 = cylinder_maximum(seed, np.pi / 2)
    res["ii_cylinder_light_90"] = {
        "orientation_deg": np.degrees(m90.orientation), "theta_i_deg": np.degrees(m90.theta_i),
        "theta_r_deg": np.degrees(m90.theta_r), "contour_distance_radii": m90.contour_distance,
        "lambert_contour_distance_radii": cylinder_maximum(Lambert(), np.pi / 2).contour_distance,
        "seed": "max at about 65 deg orientation, about 10% of the radius from the contour"}
    print(f"(ii)  light at 90 deg: maximum at theta_r = {np.degrees(m90.theta_r):.2f} deg "
          f"(theta_i = {np.degrees(m90.theta_i):.2f} deg), {100 * m90.contour_distance:.2f}% of "
          f"the radius in from the contour   [seed: 65 deg, about 10%; Lambert: at the contour]")

    m60 = cylinder_maximum(seed, np.pi / 3)
    l60 = cylinder_maximum(Lambert(), np.pi / 3)
    res["iii_cylinder_light_60"] = {"orientation_deg": np.degrees(m60.orientation),
                                    "lambert_orientation_deg": np.degrees(l60.orientation),
                                    "seed": "near -50 (Lambert -60)"}
    print(f"(iii) light at 60 deg: maximum at {np.degrees(m60.orientation):.2f} deg "
          f"(Lambert {np.degrees(l60.orientation):.2f})   [seed: near -50, Lambert -60]")

    ps = np.round(np.linspace(0.6, 1.0, 9), 3)
    rho = [Wolff(n=1.7, p=float(p)).total_albedo for p in ps]
    res["fig5_rho_of_p_n17"] = {"p": ps.tolist(), "rho": rho}
    print("Fig. 5 (n = 1.7): " + ", ".join(f"rho({p:g}) = {r:.4f}" for p, r in zip(ps, rho,
                                                                                   strict=True)))

    m1 = Wolff(n=1.7, p=1.0)
    mu, w = np.polynomial.legendre.leggauss(200)
    mu, w = (mu + 1) / 2, w / 2
    dhr = float(2 * np.pi * np.sum(w * m1.brdf(1.0, mu) * mu))
    t0 = 1 - float(fresnel(0.0, 1.7))
    res["energy_p1_n17"] = {"dhr_normal_incidence": dhr, "one_minus_F0": t0, "ratio": dhr / t0}
    print(f"Energy (p = 1): hemispherical reflectance at normal incidence {dhr:.6f} against "
          f"1 - F(0, n) = {t0:.6f} (ratio {dhr / t0:.4f})")
    path = write_json("seed_claims", {"metadata": metadata(), "results": res}, args.out)
    print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
