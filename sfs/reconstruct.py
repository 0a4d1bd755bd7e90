"""From photographs to a mesh in one call: :func:`reconstruct`.

The stages are those a user would chain by hand, each one of the library's front doors:

1. lights: a light file or array (``lights=``), or calibration from a sphere's photographs
   (``calibrate=``, :func:`sfs.calibration.calibrate_lights`);
2. the capture: :func:`sfs.io.read_folder` (or :func:`sfs.io.read_diligent` for DiLiGenT's
   layout), with the lights of stage 1;
3. normals: :func:`sfs.photometric_stereo`;
4. depth: :func:`sfs.integrate` on the pixels photometric stereo stands behind, perspective
   when the capture has intrinsics (``K.txt``, DiLiGenT) or ``K=`` is given;
5. mesh: :func:`sfs.export.depth_to_mesh`, with the normals and the albedo as vertex data.

With ``out=`` the normal map, depth, albedo, mesh, lights and a JSON summary are written there.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from reflectance import Lambert, get_model

from ._checks import check_K
from ._contract import STOPPED, IntermediateResult, SolverResult
from ._ps_ambient import check_ambient
from .capture import Capture
from .integration import IntegrationResult, integrate
from .photometric_stereo import PSResult, photometric_stereo

__all__ = ["reconstruct", "ReconstructionResult", "RECONSTRUCTION_STAGES", "OUTPUT_FILES"]

#: The stages, in order, as the callback's ``method`` names them.
RECONSTRUCTION_STAGES = ("lights", "capture", "normals", "depth", "mesh")

#: What ``out=`` receives: the files' names in the output folder.
OUTPUT_FILES = {"normals": "normals.png", "depth": "depth.tiff", "albedo": "albedo.tiff",
                "mesh": "mesh.ply", "lights": "lights.json", "summary": "summary.json"}


@dataclass(kw_only=True)
class ReconstructionResult(SolverResult):
    """What :func:`reconstruct` returns (with the fields of :class:`SolverResult`).

    Attributes
    ----------
    normals : ndarray (H, W, 3)
        Unit normals (library frame), NaN where not ``valid``.
    albedo : ndarray (H, W) or (H, W, C)
        Photometric stereo's albedo, NaN where not ``valid``.
    depth : ndarray (H, W) or None
        :func:`sfs.integrate`'s depth (perspective: along the optical axis, up to a global
        scale; orthographic: height in pixels, up to a constant), NaN where not ``valid``;
        None when the run stopped before it.
    valid : ndarray (H, W) bool
        Pixels with a normal that photometric stereo stands behind (its ``valid``); the mesh
        has one vertex per valid pixel.
    mesh : trimesh.Trimesh or None
        The surface (None when the run stopped before it).
    light_directions : ndarray (K, 3)
        The lights used (unit, toward the lights).
    light_intensities : ndarray (K,) or (K, C)
        Their intensities (ones when unknown).
    K : ndarray (3, 3) or None
        The intrinsics the depth and mesh used (None: orthographic).
    capture : Capture
        What was read.
    ps : PSResult
        Photometric stereo's result.
    integration : IntegrationResult or None
        Integration's result.
    calibration : CalibrationResult or None
        The light calibration's result, when the lights came from a sphere.
    files : dict
        Output name -> path written (empty without ``out``).
    stage_times : dict
        Seconds per stage.
    """

    normals: np.ndarray
    albedo: np.ndarray
    depth: np.ndarray | None
    valid: np.ndarray
    mesh: Any
    light_directions: np.ndarray
    light_intensities: np.ndarray
    K: np.ndarray | None  # noqa: N815 - the usual symbol
    capture: Capture
    ps: PSResult
    integration: IntegrationResult | None = None
    calibration: Any = None
    files: dict[str, str] = field(default_factory=dict)
    stage_times: dict[str, float] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """The result as JSON-serialisable numbers (what ``out/summary.json`` holds).

        Returns
        -------
        dict
            Success, message, pixel and mesh counts, the PS and integration methods and
            messages, fitted parameters, stage times, files and (with ground truth) the angular
            errors.
        """
        from .metrics import error_summary

        out: dict[str, Any] = {
            "name": self.capture.name, "success": self.success, "message": self.message,
            "lights": int(len(self.light_directions)), "pixels": int(self.valid.sum()),
            "ps": {"method": self.ps.method, "model": self.ps.model, "success": self.ps.success,
                   "message": self.ps.message},
            "perspective": self.K is not None, "time_s": self.time,
            "stage_times_s": dict(self.stage_times), "files": dict(self.files)}
        if self.ps.params:
            out["ps"]["params"] = dict(self.ps.params)
        if self.ps.ambient is not None:
            out["ps"]["ambient"] = self.ps.ambient.tolist()
        if self.integration is not None:
            out["integration"] = {"method": self.integration.method,
                                  "success": self.integration.success,
                                  "message": self.integration.message}
        if self.mesh is not None:
            out["mesh"] = {"vertices": int(len(self.mesh.vertices)),
                           "faces": int(len(self.mesh.faces))}
        if self.calibration is not None:
            out["calibration"] = {"method": self.calibration.method,
                                  "success": self.calibration.success,
                                  "message": self.calibration.message}
        if self.capture.normals is not None:
            out["errors"] = error_summary(self.normals, self.capture.normals, self.capture.mask)
        return out


def reconstruct(folder: str | Path, lights: Any = None, mask: Any = None, *,
                calibrate: str | Path | None = None, sphere: str = "chrome",
                sphere_mask: Any = None, calibration_model: Any = None,
                method: str | Callable | None = None, model: Any = "lambert",
                fit: tuple[str, ...] = (), ambient: str | None = None,
                integration: str | Callable | None = None, K: Any = None,
                intensities: Any = None, linearize: Any = None, dark: Any = None,
                max_jump: float | None = None, out: str | Path | None = None,
                callback: Callable | None = None) -> ReconstructionResult:
    """Lights, normals, depth and a mesh from a folder of photographs.

    Parameters
    ----------
    folder : path
        A capture folder in any layout :func:`sfs.io.read_folder` reads, or DiLiGenT's
        (``filenames.txt``).
    lights : path or array_like (K, 3), optional
        A light file or directions; default the folder's own light file (see
        :func:`sfs.io.read_folder`). Not with ``calibrate``.
    mask : path, array_like (H, W), "all" or "auto", optional
        As :func:`sfs.io.read_folder`'s ``mask``.
    calibrate : path, optional
        A folder of photographs of a sphere under the same lights, one per light in the same
        (natural) order as the capture's images: the lights come from
        :func:`sfs.calibration.calibrate_lights`.
    sphere : {"chrome", "matte"}
        The calibration sphere's kind.
    sphere_mask : path or array_like (H, W), optional
        The sphere's mask; default the mask found in ``calibrate`` or its automatic mask.
    calibration_model : str or ReflectanceModel, optional
        A matte sphere's reflectance (default Lambert).
    method : str or callable, optional
        :func:`sfs.photometric_stereo`'s method.
    model : str or ReflectanceModel
        :func:`sfs.photometric_stereo`'s model (a registered name or a model); a model whose
        radiance depends on the view gets the per-pixel views of ``K`` when there is one.
    fit : tuple of str
        :func:`sfs.photometric_stereo`'s ``fit``.
    ambient : {None, "estimate"}
        :func:`sfs.photometric_stereo`'s ``ambient`` (each image's additive offset).
    integration : str or callable, optional
        :func:`sfs.integrate`'s method (default ``"poisson"``).
    K : (3, 3) array_like, optional
        Intrinsics; default the capture's (``K.txt``, DiLiGenT), else orthographic.
    intensities, linearize, dark : optional
        As :func:`sfs.io.read_folder`'s; ``linearize`` and ``dark`` also apply to the
        calibration photographs.
    max_jump : float, optional
        :func:`sfs.export.depth_to_mesh`'s cut at depth discontinuities.
    out : path, optional
        A folder (created) receiving :data:`OUTPUT_FILES`.
    callback : callable, optional
        ``callback(IntermediateResult)`` after each stage (``iteration`` 1 for the first,
        ``method`` the stage's name, ``energy`` its residual where it has one, else NaN);
        raising ``StopIteration`` stops after that stage (``success`` False).

    Returns
    -------
    ReconstructionResult
        ``success`` when every stage succeeded; ``message`` names the stages that did not.

    Raises
    ------
    ValueError
        Naming the argument or file: anything the stages' front doors refuse, ``lights`` and
        ``calibrate`` both given, a calibration folder whose image count differs from the
        capture's, or calibrated lights that are not all valid.
    """
    t0 = time.perf_counter()
    if lights is not None and calibrate is not None:
        raise ValueError("give lights or calibrate, not both")
    if K is not None:
        K = check_K(K)
    check_ambient(ambient)  # before the calibration and the reading, which take time
    out_dir = _check_out(out)
    times: dict[str, float] = {}
    stopped = False

    def stage(i: int, name: str, energy: float = math.nan) -> None:
        nonlocal stopped
        times[name] = time.perf_counter() - t_stage
        if callback is not None and not stopped:
            try:
                callback(IntermediateResult(iteration=i, energy=float(energy), method=name,
                                            level=i - 1, level_iteration=1))
            except StopIteration:
                stopped = True

    t_stage = time.perf_counter()
    calibration = None
    if calibrate is not None:
        calibration = _calibrate(calibrate, sphere, sphere_mask, calibration_model, linearize,
                                 dark)
        lights, intensities = calibration.directions, calibration.intensities
    stage(1, "lights")
    t_stage = time.perf_counter()
    from .io import read_capture

    cap = read_capture(folder, lights=lights, mask=mask, intensities=intensities,
                       linearize=linearize, dark=dark)
    if calibration is not None and len(cap.light_directions) != len(calibration.directions):
        raise ValueError(f"calibrate: {len(calibration.directions)} sphere images for "
                         f"{len(cap.light_directions)} images in {folder}")
    cam = K if K is not None else cap.K
    stage(2, "capture")
    t_stage = time.perf_counter()
    mdl = get_model(model)
    view_dependent = not isinstance(mdl, Lambert) and method in (None, "model")
    ps = photometric_stereo(cap.images, cap.light_directions, cap.mask, method=method,
                            model=mdl, fit=tuple(fit), K=cam if view_dependent else None,
                            ambient=ambient)
    stage(3, "normals", ps.residual_rms if ps.valid.any() else math.nan)
    depth = mesh = integ = None
    valid = ps.valid
    if not stopped:
        t_stage = time.perf_counter()
        integ = integrate(np.where(valid[..., None], ps.normals, 0.0), valid,
                          method=integration, K=cam)
        depth = integ.depth
        stage(4, "depth", integ.residual_rms)
    if not stopped:
        from .export import depth_to_mesh

        t_stage = time.perf_counter()
        mesh = depth_to_mesh(depth, valid, K=cam, normals=ps.normals,
                             albedo=_display_albedo(ps.albedo, valid), max_jump=max_jump)
        stage(5, "mesh")
    failed = [name for name, r in (("lights", calibration), ("normals", ps),
                                   ("depth", integ)) if r is not None and not r.success]
    message = ("stopped by the callback after the " + list(times)[-1] + " stage; " + STOPPED
               if stopped else "reconstructed" if not failed
               else "reconstructed, but " + ", ".join(failed) + " did not succeed")
    res = ReconstructionResult(
        success=not failed and not stopped, message=message, method=ps.method,
        iterations=len(times), history=[], normals=ps.normals, albedo=ps.albedo, depth=depth,
        valid=valid, mesh=mesh, light_directions=cap.light_directions,
        light_intensities=cap.light_intensities, K=cam, capture=cap, ps=ps, integration=integ,
        calibration=calibration, stage_times=times)
    res.time = time.perf_counter() - t0
    if out_dir is not None:
        res.files = _write(out_dir, res)
        res.time = time.perf_counter() - t0
    return res


def _check_out(out: str | Path | None) -> Path | None:
    if out is None:
        return None
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise ValueError(f"out {p} exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"out {p} cannot be created: {e.strerror or e}") from None
    return p


def _calibrate(folder, sphere, sphere_mask, model, linearize, dark):
    from .calibration import calibrate_lights
    from .io import read_folder

    cap = read_folder(folder, lights=False, mask=sphere_mask, linearize=linearize, dark=dark,
                      color="gray")
    res = calibrate_lights(cap.images, cap.mask, sphere=sphere, model=model)
    if not np.all(res.valid):
        bad = ", ".join(cap.meta["files"][i] for i in np.flatnonzero(~np.asarray(res.valid)))
        raise ValueError(f"calibrate: no light found in {bad} ({folder}): {res.message}")
    return res


def _display_albedo(albedo: np.ndarray, valid: np.ndarray) -> np.ndarray | None:
    """The albedo scaled to [0, 1] by its 99th percentile over the valid pixels (vertex colours)."""
    if not valid.any():
        return None
    a = np.asarray(albedo, float)
    top = np.nanpercentile(a[valid], 99)
    scaled = a / top if np.isfinite(top) and top > 0 else np.zeros_like(a)
    return np.where(np.isfinite(scaled), np.clip(scaled, 0.0, 1.0), 0.0)


def _write(out: Path, res: ReconstructionResult) -> dict[str, str]:
    from .export import write_map, write_mesh, write_normal_map
    from .io import write_lights

    files: dict[str, str] = {}
    paths = {k: out / v for k, v in OUTPUT_FILES.items()}
    write_normal_map(paths["normals"], res.normals, res.valid)
    files["normals"] = str(paths["normals"])
    write_map(paths["albedo"], res.albedo if res.albedo.ndim == 2 else res.albedo.mean(-1),
              res.valid)
    files["albedo"] = str(paths["albedo"])
    if res.depth is not None:
        write_map(paths["depth"], res.depth, res.valid)
        files["depth"] = str(paths["depth"])
    if res.mesh is not None:
        write_mesh(paths["mesh"], res.mesh)
        files["mesh"] = str(paths["mesh"])
    write_lights(paths["lights"], res.light_directions, res.light_intensities)
    files["lights"] = str(paths["lights"])
    files["summary"] = str(paths["summary"])
    res.files = files
    text = json.dumps(res.summary(), indent=2, default=float)
    paths["summary"].write_text(text + "\n")
    return files
