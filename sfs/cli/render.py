"""``sfs render``: a synthetic scene rendered to a DiLiGenT-layout folder."""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path

import reflectance

from .common import EXIT_OK, model_arguments, parse_params
from .files import optional_array

__all__ = ["add_parser", "run", "parse_lights", "render_memory", "memory_budget",
           "check_render_memory"]


def add_parser(sub) -> argparse.ArgumentParser:
    """Add the ``render`` subcommand to ``sub`` (an argparse subparsers object).

    Parameters
    ----------
    sub : argparse subparsers action
        What ``add_subparsers`` returned.

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser.
    """
    p = sub.add_parser("render", help="render a synthetic scene to a DiLiGenT-layout folder")
    p.add_argument("scene", metavar="SCENE", help="sphere, cylinder, ellipsoid, vase, ripple, "
                   "peaks, terrain, ramp_with_step")
    model_arguments(p)
    p.add_argument("--scene-param", action="append", metavar="K=V", help="scene parameter")
    p.add_argument("--lights", required=True, metavar="SPEC",
                   help="ring:N[:slant_deg] | hemisphere:N | FILE | x,y,z")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--size", default="128,128", metavar="H,W", help="image size")
    p.add_argument("--noise", type=float, default=None, metavar="S",
                   help="Gaussian noise, a fraction of the image maximum")
    p.add_argument("--shadows", choices=("attached", "cast"), default="attached")
    p.add_argument("--K", default=None, metavar="FILE", dest="K", help="3 x 3 intrinsics "
                   "(.txt/.npy) of a perspective camera (default orthographic); written to the "
                   "folder as K.txt, which sfs ps reads")
    p.add_argument("--supersample", type=int, default=4)
    p.add_argument("--seed", type=int, default=None, help="seed of the noise and the scene")
    p.add_argument("--json", action="store_true", help="machine-readable summary on stdout")
    p.set_defaults(func=run)
    return p


#: Upper bounds of what ``datasets_synth.render`` holds at its peak, in bytes: per pixel (the grid,
#: geometry, mask and coverage), per sub-sample of the silhouette's detection grid, and per
#: quadrature node and radiance value of one batch of the silhouette band's shading.
_BYTES_PIXEL, _BYTES_DETECT, _BYTES_NODE = 256, 64, 256
#: Per pixel, light and channel: the images and the shading's temporaries. Lambert and Wolff
#: shade one light at a time; the other models all lights at once.
_BYTES_LIGHT = {"lambert": 24, "wolff": 24}
_BYTES_LIGHT_DEFAULT = 144
#: The renderer's batches: detection sub-samples, and radiance values shaded at once (its
#: ``_CHUNK``); a silhouette pixel takes ``3 supersample^2`` nodes.
_DETECT_BATCH, _SHADE_BATCH = 1 << 20, 1 << 21
#: The most quadrature points per strip side ``sfs render`` accepts: beyond double precision.
MAX_SUPERSAMPLE = 64
#: The share of the available memory a render may take.
MEMORY_FRACTION = 0.75
#: The budget when the available memory cannot be read.
FALLBACK_BUDGET = 4 << 30


def render_memory(shape: tuple[int, int], n_lights: int, supersample: int = 4,
                  channels: int = 1, model: str | None = None) -> int:
    """An upper estimate of the peak memory of ``datasets_synth.render``, in bytes.

    Parameters
    ----------
    shape : (int, int)
        ``(H, W)`` of the images.
    n_lights : int
        Number of lights K.
    supersample : int
        Sub-samples per pixel side on the silhouette (1 for a scene without one: the render
        supersamples analytic scenes only).
    channels : int
        1 for grey, 3 for per-channel intensities.
    model : str, optional
        The reflectance model's name (None: the most a model needs).

    Returns
    -------
    int
        Bytes: the pixel grid and geometry, the K images, and for the silhouette's band (taken
        as at most 16 times the image's half-perimeter in pixels) its detection grid, one batch
        of its quadrature nodes and its values.
    """
    h, w = (int(v) for v in shape)
    k, s, c = int(n_lights), int(supersample), int(channels)
    pixels = h * w
    total = pixels * (_BYTES_PIXEL + _BYTES_LIGHT.get(model, _BYTES_LIGHT_DEFAULT) * k * c)
    if s > 1:
        band = min(pixels, 16 * (h + w))  # the band's pixels, some rings along the silhouette
        nodes = band * 3 * s * s * k * c
        batch = min(nodes, max(_SHADE_BATCH, 3 * s * s * k * c))
        total += (min(pixels * 16, _DETECT_BATCH) * _BYTES_DETECT + batch * _BYTES_NODE
                  + band * k * c * 16)
    return total


def memory_budget() -> int:
    """The bytes a render may use: :data:`MEMORY_FRACTION` of the memory available now.

    Returns
    -------
    int
        From ``psutil`` when installed, else ``/proc/meminfo`` (``MemAvailable``), else
        ``os.sysconf``'s free pages; :data:`FALLBACK_BUDGET` when none can be read.
    """
    available = None
    try:
        import psutil

        available = int(psutil.virtual_memory().available)
    except Exception:  # noqa: BLE001 - not installed or not supported here: the next source
        try:
            with open("/proc/meminfo") as f:
                for line in f:
                    if line.startswith("MemAvailable:"):
                        available = int(line.split()[1]) * 1024
                        break
        except (OSError, ValueError, IndexError):
            pass
        if available is None:
            try:
                available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
            except (AttributeError, OSError, ValueError):
                pass
    if not available or available <= 0:
        return FALLBACK_BUDGET
    return int(MEMORY_FRACTION * available)


def check_render_memory(shape: tuple[int, int], n_lights: int, supersample: int,
                        channels: int = 1, budget: int | None = None,
                        model: str | None = None) -> None:
    """Refuse a render whose estimate (:func:`render_memory`) exceeds the memory budget.

    Parameters
    ----------
    shape : (int, int)
        ``(H, W)``, from ``--size``.
    n_lights : int
        Number of lights.
    supersample : int
        From ``--supersample``.
    channels : int
        1 or 3.
    budget : int, optional
        Bytes (default :func:`memory_budget`).
    model : str, optional
        The reflectance model's name, as for :func:`render_memory`.

    Raises
    ------
    ValueError
        Naming ``--size`` and ``--supersample``, with the estimate and the budget.
    """
    need = render_memory(shape, n_lights, supersample, channels, model)
    budget = memory_budget() if budget is None else int(budget)
    if need <= budget:
        return
    h, w = shape
    lights = f"{n_lights} light" + ("s" if n_lights != 1 else "")
    raise ValueError(f"--size {h},{w} with --supersample {supersample} and {lights} needs about "
                     f"{need / 2**30:,.1f} GiB, more than the {budget / 2**30:,.1f} GiB this "
                     f"render may use ({MEMORY_FRACTION:.0%} of the available memory); use a "
                     "smaller --size or --supersample")


def _parse_size(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--size expects H,W (two integers), got {text!r}") from None
    if h <= 0 or w <= 0:
        raise ValueError(f"--size must be positive, got {text!r}")
    return h, w


def parse_lights(spec: str):
    """Parse a ``--lights`` value into lights.

    Parameters
    ----------
    spec : str
        ``ring:N[:slant_deg]`` (N lights on a cone about the view axis, slant 30 degrees by
        default), ``hemisphere:N``, a DiLiGenT light file or folder, or one direction ``x,y,z``.

    Returns
    -------
    datasets_synth.DirectionalLights

    Raises
    ------
    ValueError
        If ``spec`` is none of these.
    """
    import datasets_synth as ds  # the CLI joins the layers, lazily

    head, _, rest = spec.partition(":")
    try:
        if head in ("ring", "hemisphere"):
            parts = rest.split(":")
            n = int(parts[0])
            if n < 1 or render_memory((1, 1), n, 1) > memory_budget():
                raise ValueError
            if head == "hemisphere":
                if len(parts) > 1:
                    raise ValueError
                return ds.hemisphere(n)
            slant = math.radians(float(parts[1])) if len(parts) > 1 else math.radians(30)
            return ds.ring(n, slant)
    except (ValueError, IndexError):
        raise ValueError(f"--lights {spec!r}: expected ring:N[:slant_deg] or hemisphere:N "
                         "with N a positive number of lights that fits in memory") from None
    if Path(spec).exists():
        from ..io import read_numbers

        # one-line errors naming the file (an empty file, a bad row), not numpy's warnings
        f = Path(spec) / "light_directions.txt" if Path(spec).is_dir() else Path(spec)
        read_numbers(f, "light directions", (3,))
        if f.with_name("light_intensities.txt").is_file():
            read_numbers(f.with_name("light_intensities.txt"), "light intensities", (1, 3))
        return ds.read_lights(spec)
    try:
        xyz = [float(v) for v in spec.split(",")]
    except ValueError:
        xyz = []
    if len(xyz) != 3:
        raise ValueError(f"--lights {spec!r}: expected ring:N[:slant_deg], hemisphere:N, a light "
                         "file or x,y,z")
    return ds.DirectionalLights(xyz)


def run(args: argparse.Namespace) -> int:
    """Render the scene and write the DiLiGenT-layout folder ``args.out``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments of ``sfs render``.

    Returns
    -------
    int
        The exit code, 0.

    Raises
    ------
    ValueError
        For an unknown scene, model or parameter, or a bad ``--size`` or ``--lights``.
    """
    import datasets_synth as ds  # the CLI joins the layers, lazily

    scene_params = parse_params(args.scene_param, "--scene-param")
    if args.scene == "terrain" and args.seed is not None:
        scene_params.setdefault("rng", args.seed)
    if not 1 <= args.supersample <= MAX_SUPERSAMPLE:
        raise ValueError(f"--supersample must be 1 to {MAX_SUPERSAMPLE} (Gauss-Legendre points "
                         f"per strip; more add nothing in double precision), got "
                         f"{args.supersample}")
    size = _parse_size(args.size)
    check_render_memory(size, 1, args.supersample)  # before the scene allocates its grid
    out_dir = Path(args.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {args.out} is a file, not a folder")
    scene = ds.get_scene(args.scene, shape=size, **scene_params)
    model = reflectance.get_model(args.model, **parse_params(args.param, "--param"))
    lights = parse_lights(args.lights)
    e = lights.intensities
    check_render_memory(size, len(lights), args.supersample if scene.analytic else 1,
                        1 if e.ndim == 1 else e.shape[1], model=model.to_dict()["model"])
    bundle = ds.render(scene, model, lights, shadows=args.shadows, noise=args.noise,
                       rng=args.seed, supersample=args.supersample,
                       camera=optional_array(args.K, "--K"))
    out = ds.export_diligent(bundle, args.out)
    summary = {"out": str(out), "scene": scene.name, "model": bundle.model,
               "lights": len(lights), "shape": list(bundle.shape),
               "mask_pixels": int(bundle.mask.sum()), "max": float(bundle.images.max())}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {len(lights)} images of {scene.name} ({model!r}) to {out}")
    return EXIT_OK
