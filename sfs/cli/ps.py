"""``sfs ps``: photometric stereo on a DiLiGenT-layout or plain folder."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import reflectance

from . import files
from .common import EXIT_OK, EXIT_SOLVER_FAILURE, model_arguments, parse_params
from .files import check_out_file, read_array, write_normals

__all__ = ["add_parser", "run", "capture_arguments", "reading_arguments", "reading_options",
           "read_capture"]


def capture_arguments(p: argparse.ArgumentParser) -> None:
    """Add FOLDER and the reading options (``--lights`` ... ``--dark``) of a capture folder.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The subcommand's parser.
    """
    p.add_argument("folder", metavar="FOLDER")
    reading_arguments(p)


def reading_arguments(p: argparse.ArgumentParser, *, lights: bool = True) -> None:
    """Add the reading options of a capture folder: ``--lights`` ... ``--dark``.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The subcommand's parser.
    lights : bool
        Add ``--lights`` and ``--intensities``; without them the folder is read as images
        alone (``lights=False``), as ``sfs calibrate`` reads a sphere.
    """
    if lights:
        p.add_argument("--lights", default=None, metavar="FILE", help="light file: rows of "
                       "x y z, count-prefixed, RTI .lp or JSON (default: found in FOLDER or its "
                       "parent)")
    else:
        p.set_defaults(lights=False, intensities=None)
    p.add_argument("--mask", default=None, metavar="FILE", help="mask image, or 'all' or 'auto' "
                   "(default: found by name, else the alpha, else automatic)")
    if lights:
        p.add_argument("--intensities", default=None, metavar="FILE", help="per-light "
                       "intensities (rows of 1 or 3 numbers), or 'estimate' (sfs ps: "
                       "semi-calibrated, the directions known)")
    p.add_argument("--linearize", default=None, metavar="none|srgb|GAMMA", help="decoding of "
                   "the stored values (default none; 8-bit images warn)")
    p.add_argument("--dark", default=None, metavar="FILE", help="dark frame subtracted from "
                   "every image ('none': ignore a dark.* file in FOLDER)")


def reading_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of :func:`sfs.read_folder` that the reading options give.

    Parameters
    ----------
    args : argparse.Namespace
        With the attributes that :func:`capture_arguments` adds (``--lights`` ... ``--dark``).

    Returns
    -------
    dict
        ``lights``, ``mask``, ``intensities``, ``linearize`` (a gamma as a float) and ``dark``
        (False for ``--dark none``); None where the option was not given.

    Raises
    ------
    ValueError
        For a ``--linearize`` that is neither none, srgb nor a gamma > 0.
    """
    estimate = args.intensities == "estimate"  # semi-calibrated: the solver estimates them
    opts = {"lights": args.lights, "mask": args.mask,
            "intensities": None if estimate else args.intensities,
            "linearize": args.linearize, "dark": args.dark}
    if opts["linearize"] is not None and opts["linearize"].lower() not in ("none", "srgb"):
        try:
            opts["linearize"] = float(opts["linearize"])
        except ValueError:
            opts["linearize"] = float("nan")
        if not opts["linearize"] > 0 or opts["linearize"] == float("inf"):
            raise ValueError(f"--linearize must be none, srgb or a gamma > 0, got "
                             f"{args.linearize!r}")
    if opts["dark"] is not None and opts["dark"].lower() == "none":
        opts["dark"] = False
    return opts


def read_capture(args: argparse.Namespace):
    """The capture of ``args.folder``, read as DiLiGenT's layout or by :func:`sfs.read_folder`.

    A reading option (``--lights`` ... ``--dark``) makes even a DiLiGenT folder a plain one.

    Parameters
    ----------
    args : argparse.Namespace
        With the attributes that :func:`capture_arguments` adds.

    Returns
    -------
    sfs.Capture

    Raises
    ------
    ValueError
        From the readers, naming the file or option.
    """
    from .._io_lights import find_light_file
    from ..io import read_capture

    folder = Path(args.folder)
    opts = reading_options(args)
    if getattr(args, "uncalibrated", False) and opts["lights"] is None and folder.is_dir() \
            and not (folder / "filenames.txt").is_file() and find_light_file(folder) is None:
        opts["lights"] = False  # no light file needed; one that is there is the comparison
    return read_capture(folder, **opts)


def _out_suffixes() -> tuple[str, ...]:
    return tuple(getattr(files, "NORMAL_MAP_SUFFIXES", (".npz", ".png")))


def add_parser(sub) -> argparse.ArgumentParser:
    """Add the ``ps`` subcommand to ``sub`` (an argparse subparsers object).

    Parameters
    ----------
    sub : argparse subparsers action
        What ``add_subparsers`` returned.

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser.
    """
    p = sub.add_parser("ps", help="photometric stereo on a DiLiGenT-layout or plain folder")
    capture_arguments(p)
    p.add_argument("--method", default=None, help="lstsq | robust | l1 | model "
                   "(default: lstsq for Lambert, model otherwise)")
    model_arguments(p)
    p.add_argument("--fit", default=None, metavar="NAMES", help="material parameters shared by "
                   "the object to estimate with the model, comma-separated (e.g. n or sigma)")
    p.add_argument("--ambient", default=None, choices=("estimate",), help="estimate and "
                   "subtract each image's additive offset (room light, black level) from the "
                   "pixels the fit puts in attached shadow; the offsets go in the JSON")
    p.add_argument("--uncalibrated", action="store_true", help="find the lights too (no light "
                   "file needed; one that is there is compared against); with --out they are "
                   "written beside the normals as <name>_lights.json")
    p.add_argument("--K", default=None, metavar="FILE", dest="K", help="3 x 3 intrinsics "
                   "(.txt/.npy; default the folder's K.txt): per-pixel views for the model fit")
    p.add_argument("--out", default=None, metavar="FILE", help="normals to "
                   f"{' or '.join(_out_suffixes())}")
    p.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    p.set_defaults(func=run)
    return p


def _found_lights(res: Any, cap: Any, normals_out: str | None) -> dict[str, Any]:
    """The lights that uncalibrated photometric stereo found, for the JSON.

    With their errors against a light file that is there, and the file they are written to
    beside ``normals_out``.
    """
    import numpy as np

    from ..io import write_lights
    from ..uncalibrated import light_errors

    out: dict[str, Any] = {"light_directions": res.light_directions.tolist(),
                           "light_intensities": res.light_intensities.tolist(),
                           "gbr": [float(v) for v in res.gbr],
                           "gbr_determined": bool(res.gbr_determined)}
    if np.all(np.isfinite(cap.light_directions)):
        # the readers divided the images by the file's intensities: the truth is then uniform
        out.update(light_errors(res, cap.light_directions, np.ones(len(cap.light_directions))))
    if normals_out:
        p = Path(normals_out)
        out["lights_out"] = write_lights(p.with_name(p.stem + "_lights.json"),
                                         res.light_directions, res.light_intensities)
    return out


def run(args: argparse.Namespace) -> int:
    """Recover the normals of ``args.folder``; with ground truth, report the angular errors.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments of ``sfs ps``.

    Returns
    -------
    int
        The exit code: 0, or 2 if the solver did not succeed.

    Raises
    ------
    ValueError
        For an unreadable folder, an unknown model or method, or a bad ``--out``.
    """
    from ..metrics import error_summary
    from ..photometric_stereo import photometric_stereo

    check_out_file(args.out, "--out", _out_suffixes())
    folder = Path(args.folder)
    cap = read_capture(args)
    model = reflectance.get_model(args.model, **parse_params(args.param, "--param"))
    fit = tuple(f.strip() for f in args.fit.split(",") if f.strip()) if args.fit else ()
    if args.uncalibrated:
        from ..uncalibrated import uncalibrated_photometric_stereo

        if fit or args.ambient:
            raise ValueError("--fit and --ambient go with calibrated photometric stereo, not "
                             "--uncalibrated")
        res = uncalibrated_photometric_stereo(cap.images, cap.mask, model=model,
                                              method=args.method or "auto")
    else:
        K = read_array(args.K, "K") if args.K else cap.K
        if isinstance(model, reflectance.Lambert) or args.method not in (None, "model"):
            K = None  # only the model fit has a view-dependent radiance
        res = photometric_stereo(cap.images, cap.light_directions, cap.mask, model=model,
                                 method=args.method, fit=fit, K=K, ambient=args.ambient,
                                 intensities="estimate" if args.intensities == "estimate"
                                 else None)
    out: dict[str, Any] = {"folder": str(folder), "method": res.method, "model": res.model,
                           "pixels": int(res.valid.sum()), "message": res.message,
                           "success": res.success, "time_s": res.timings.get("total")}
    if args.uncalibrated:
        out.update(_found_lights(res, cap, args.out))
    elif res.light_intensities is not None:
        out["light_intensities"] = res.light_intensities.tolist()
    if res.ambient is not None:
        out["ambient"] = res.ambient.tolist()
    if res.params:
        out["params"] = res.params
        out["at_bound"] = list(res.at_bound)
    if cap.normals is not None:
        out.update(error_summary(res.normals, cap.normals, cap.mask))
    if args.out:
        write_normals(args.out, res.normals, res.albedo, res.valid)
        out["out"] = args.out
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{cap.name}: {res.message} in {out['time_s']:.2f} s")
        if cap.normals is not None:
            print("| method | model | mean (deg) | median (deg) | p90 (deg) |")
            print("|---|---|---|---|---|")
            print(f"| {res.method} | {res.model['model']} | {out['mean_angular_error_deg']:.3f} | "
                  f"{out['median_angular_error_deg']:.3f} | {out['p90_angular_error_deg']:.3f} |")
    return EXIT_OK if res.success else EXIT_SOLVER_FAILURE
