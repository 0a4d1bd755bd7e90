"""Reproduce the seed's quantitative claims (Wolff 1994; docs/reflectance.md section 7, i-iii).

The numbers come from the cases of ``sfs bench --suite paper`` (``sfs/bench/paper.py``, which
also draws the figures). Prints them and writes ``benchmarks/results/seed_claims.json``:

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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _meta import metadata, write_json  # noqa: E402

from reflectance import Wolff  # noqa: E402
from sfs.bench import paper  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    m = paper.SEED_MODEL
    res: dict = {"model": Wolff(**m).to_dict()}

    v = paper.validity_map({**m, "resolution_deg": 0.05}, None, False)
    a5, a10 = v["tol_5pct_deg"], v["tol_10pct_deg"]
    res["i_lambert_validity_deg"] = {"tol_5pct": a5, "tol_10pct": a10, "seed": "about 50"}
    print(f"(i)   Lambert within 5% while theta_i, theta_r <= {a5:.1f} deg "
          f"(10%: {a10:.1f} deg)   [seed: about 50 deg]")

    c = paper.fig6_cylinder(dict(m), None, False)
    m90, m60 = c["light_90"], c["light_60"]
    res["ii_cylinder_light_90"] = {
        "orientation_deg": m90["orientation_deg"], "theta_i_deg": m90["theta_i_deg"],
        "theta_r_deg": m90["theta_r_deg"], "contour_distance_radii": m90["contour_distance_radii"],
        "lambert_contour_distance_radii": m90["lambert_contour_distance_radii"],
        "seed": "max at about 65 deg orientation, about 10% of the radius from the contour"}
    print(f"(ii)  light at 90 deg: maximum at theta_r = {m90['theta_r_deg']:.2f} deg "
          f"(theta_i = {m90['theta_i_deg']:.2f} deg), {100 * m90['contour_distance_radii']:.2f}%"
          " of the radius in from the contour   [seed: 65 deg, about 10%; Lambert: at the "
          "contour]")
    res["iii_cylinder_light_60"] = {"orientation_deg": m60["orientation_deg"],
                                    "lambert_orientation_deg": m60["lambert_orientation_deg"],
                                    "seed": "near -50 (Lambert -60)"}
    print(f"(iii) light at 60 deg: maximum at {m60['orientation_deg']:.2f} deg "
          f"(Lambert {m60['lambert_orientation_deg']:.2f})   [seed: near -50, Lambert -60]")

    f5 = paper.fig5_albedo({"n": m["n"], "points": 2}, None, False)
    res["fig5_rho_of_p_n17"] = {"p": f5["p"], "rho": f5["rho"]}
    print("Fig. 5 (n = 1.7): " + ", ".join(f"rho({p:g}) = {r:.4f}"
                                           for p, r in zip(f5["p"], f5["rho"], strict=True)))

    e = paper.energy_check({"n": m["n"]}, None, False)
    res["energy_p1_n17"] = e
    print(f"Energy (p = 1): hemispherical reflectance at normal incidence "
          f"{e['dhr_normal_incidence']:.6f} against 1 - F(0, n) = {e['one_minus_F0']:.6f} "
          f"(ratio {e['ratio']:.4f})")
    path = write_json("seed_claims", {"metadata": metadata(), "results": res}, args.out)
    print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
