"""``sfs reconstruct``: photographs to lights, normals, depth and a mesh (``sfs.reconstruct``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import reflectance

from .common import EXIT_OK, EXIT_SOLVER_FAILURE, model_arguments, parse_params
from .files import read_array
from .ps import reading_arguments, reading_options

__all__ = ["add_parser", "run", "run_folder"]


def add_parser(sub) -> argparse.ArgumentParser:
    """Add the ``reconstruct`` subcommand to ``sub`` (an argparse subparsers object).

    Parameters
    ----------
    sub : argparse subparsers action
        What ``add_subparsers`` returned.

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser.
    """
    p = sub.add_parser("reconstruct", help="photographs to lights, normals, depth and a mesh")
    p.add_argument("folders", nargs="+", metavar="FOLDER", help="capture folder(s)")
    reading_arguments(p)
    p.add_argument("--calibrate", default=None, metavar="SPHERE_FOLDER",
                   help="calibrate the lights from photographs of a sphere (not with --lights)")
    p.add_argument("--sphere", default="chrome", choices=("chrome", "matte"),
                   help="the calibration sphere (default chrome)")
    p.add_argument("--sphere-model", default=None, metavar="NAME",
                   help="a matte sphere's reflectance model (default lambert)")
    p.add_argument("--method", default=None, help="photometric stereo's method "
                   "(lstsq | robust | l1 | model; default as sfs ps)")
    model_arguments(p)
    p.add_argument("--fit", default=None, metavar="NAMES",
                   help="material parameters to estimate with the model, comma-separated")
    p.add_argument("--ambient", default=None, choices=("estimate",),
                   help="estimate and subtract each image's additive offset (as sfs ps)")
    p.add_argument("--integrate", default=None, metavar="METHOD",
                   help="integration method (default poisson)")
    p.add_argument("--K", default=None, metavar="FILE", dest="K",
                   help="3 x 3 intrinsics (.txt/.npy): perspective depth and mesh")
    p.add_argument("--max-jump", type=float, default=None, metavar="SLOPE",
                   help="cut the mesh where the depth's slope exceeds SLOPE")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder (one subfolder per capture when there are several)")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="captures in parallel (several folders)")
    p.add_argument("--executor", default="local", choices=("local", "dask"))
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="dask scheduler address")
    p.add_argument("--json", action="store_true", help="the summary as JSON on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)
    return p


def _options(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of :func:`sfs.reconstruct` that ``args`` gives (JSON-serialisable)."""
    params = parse_params(args.param, "--param")
    reflectance.get_model(args.model, **params)  # an unknown model or parameter: bad input now
    if args.lights is not None and args.calibrate is not None:
        raise ValueError("--lights and --calibrate exclude each other: give one")
    fit = [f.strip() for f in args.fit.split(",") if f.strip()] if args.fit else []
    opts: dict[str, Any] = {**reading_options(args), "calibrate": args.calibrate,
                            "sphere": args.sphere, "calibration_model": args.sphere_model,
                            "method": args.method, "model_name": args.model,
                            "model_params": params, "fit": fit, "ambient": args.ambient,
                            "integration": args.integrate,
                            "max_jump": args.max_jump}
    if args.K is not None:
        opts["K"] = read_array(args.K, "K").tolist()
    return opts


def run_folder(params: dict[str, Any], rng: Any = None, arrays: bool = False) -> dict[str, Any]:
    """One capture: :func:`sfs.reconstruct` with ``params``; its JSON summary.

    Parameters
    ----------
    params : dict
        ``folder``, ``out`` and the options of :func:`_options` (a module-level function of
        JSON-serialisable parameters, so the executors of ``sfs bench`` can run it).
    rng : numpy.random.Generator, optional
        Unused (the runner's case signature).
    arrays : bool
        Unused.

    Returns
    -------
    dict
        :meth:`sfs.reconstruct.ReconstructionResult.summary`.
    """
    from ..reconstruct import reconstruct

    params = dict(params)
    model = reflectance.get_model(params.pop("model_name"), **params.pop("model_params"))
    progress = params.pop("progress", None)
    res = reconstruct(params.pop("folder"), model=model, callback=progress, **params)
    return res.summary()


class _Bar:
    """A one-line progress bar on stderr, drawn only on a terminal.

    Logs and pipes stay clean: bad input is then exactly one line there.
    """

    def __init__(self, on: bool):
        self.on, self.open = on, False

    def show(self, done: int, total: int, label: str) -> None:
        if self.on:
            width = 20
            fill = round(width * done / max(total, 1))
            line = f"[{'#' * fill}{'-' * (width - fill)}] {done}/{total} {label}"[:100]
            print(f"\r{line:<100}", end="", file=sys.stderr, flush=True)
            self.open = True

    def close(self) -> None:
        if self.open:
            print(file=sys.stderr, flush=True)
            self.open = False


def run(args: argparse.Namespace) -> int:
    """Reconstruct each folder of ``args.folders`` into ``args.out``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments of ``sfs reconstruct``.

    Returns
    -------
    int
        0, or 2 when a capture did not succeed.

    Raises
    ------
    ValueError
        For bad options, an unreadable folder or light file (one folder), or two folders of one
        name.
    """
    opts = _options(args)
    out = Path(args.out)
    folders = [Path(f) for f in args.folders]
    names = [f.resolve().name for f in folders]
    if len(set(names)) != len(names):
        raise ValueError("FOLDER: two capture folders have the same name; their results would "
                         "share one output folder")
    if args.scheduler and args.executor != "dask":
        raise ValueError("--scheduler goes with --executor dask")
    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")

    from ..reconstruct import RECONSTRUCTION_STAGES

    bar = _Bar(not args.quiet and sys.stderr.isatty())
    try:
        if len(folders) == 1:
            name, total = names[0], len(RECONSTRUCTION_STAGES)

            def progress(r) -> None:
                bar.show(r.iteration, total, f"{name}: {r.method}")

            summaries = [run_folder({**opts, "folder": str(folders[0]), "out": str(out),
                                     "progress": progress})]
        else:
            from ..bench.runner import Case, run_cases

            cases = [Case(name, run_folder, {**opts, "folder": str(f), "out": str(out / name)})
                     for f, name in zip(folders, names, strict=True)]

            def done(i, n, case, res) -> None:
                bar.show(i, n, f"{case.name}: {res.get('error') or res.get('message', '')}")

            summaries = run_cases(cases, workers=args.workers, executor=args.executor,
                                  scheduler=args.scheduler, progress=done)
            for name, s in zip(names, summaries, strict=True):
                s.setdefault("name", name)
    finally:
        bar.close()
    ok = all(s.get("success") for s in summaries)
    if args.json:
        print(json.dumps(summaries[0] if len(summaries) == 1 else summaries, indent=2,
                         default=float))
    else:
        for s in summaries:
            line = s.get("error") or s.get("message")
            extra = f", {s['mesh']['vertices']} vertices" if "mesh" in s else ""
            print(f"{s.get('name')}: {line}{extra} -> {s.get('files', {}).get('mesh', '-')}")
    return EXIT_OK if ok else EXIT_SOLVER_FAILURE
