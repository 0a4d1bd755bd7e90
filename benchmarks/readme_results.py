"""The README's "The suites" tables from the JSON that ``sfs bench --suite all --out DIR`` wrote.

Compact pivots of the suites' cases (methods as columns), in Markdown, on stdout:

    sfs bench --suite all --out results/ && python benchmarks/readme_results.py results/
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _load(folder: Path, suite: str) -> dict | None:
    p = folder / f"{suite}.json"
    return json.loads(p.read_text()) if p.is_file() else None


def _header(doc: dict) -> str:
    m, p = doc["metadata"], doc["parameters"]
    commit = (m["commit"] or "no commit")[:10] + (" (dirty)" if m.get("dirty") else "")
    return (f"`sfs bench --suite {doc['suite']}` ({p['preset']}, seed {p['seed']}, "
            f"{p['workers']} worker(s), {doc['time_s']:.0f} s; commit {commit}, "
            f"{m['machine']['cpus']} CPUs)")


def _pivot(doc: dict, row_keys: tuple[str, ...], value: str, fmt: str, methods) -> list[str]:
    rows: dict[tuple, dict[str, str]] = {}
    for c in doc["cases"]:
        key = tuple(c["params"].get(k, "") for k in row_keys)
        v = c["result"].get(value)
        rows.setdefault(key, {})[c["params"]["method"]] = \
            "error" if "error" in c["result"] else "-" if v is None else format(v, fmt)
    out = ["| " + " | ".join((*row_keys, *methods)) + " |",
           "|" + "---|" * (len(row_keys) + len(methods))]
    for key, cells in rows.items():
        out.append("| " + " | ".join((*map(str, key), *(cells.get(m, "") for m in methods)))
                   + " |")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    args = ap.parse_args(argv)
    lines: list[str] = []
    ps = _load(args.folder, "ps")
    if ps:
        lines += [f"Photometric stereo, mean angular error (deg); {_header(ps)}:", ""]
        lines += _pivot(ps, ("scene", "object", "model", "noise"), "mean_angular_error_deg",
                        ".3f", ("lstsq", "robust", "l1", "model")) + [""]
    integ = _load(args.folder, "integration")
    if integ:
        lines += [f"Normal integration, RMSE after removing the constant (px; DiLiGenT: MADE, "
                  f"mm); {_header(integ)}:", ""]
        for c in integ["cases"]:  # one value column for both measures
            r = c["result"]
            if "made_mm" in r:
                r["rmse"] = r["made_mm"]
        lines += _pivot(integ, ("scene", "object", "noise"), "rmse", ".4f",
                        ("fft", "dct", "poisson", "bilateral")) + [""]
    sfs = _load(args.folder, "sfs")
    if sfs:
        lines += [f"Shape from shading, mean angular error (deg) and time; {_header(sfs)}:", "",
                  "| case | albedo | mean (deg) | time (s) |", "|---|---|---|---|"]
        for c in sfs["cases"]:
            r = c["result"]
            mean = "error" if "error" in r else f"{r['mean_deg']:.2f}"
            t = "" if "error" in r else f"{r['time_s']:.1f}"
            lines.append(f"| {c['name']} | {c['params']['albedo']} | {mean} | {t} |")
        lines.append("")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
