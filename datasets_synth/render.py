"""The renderer: images from the same reflectance models the solvers use, with exact ground truth.

Interior pixels take ``model.radiance`` at the exact normal of the pixel centre. Pixels that the
silhouette crosses take the coverage-weighted average over ``supersample x supersample``
stratified sub-samples (background contributes 0), so ``coverage`` is the anti-aliased mask.
"""

from __future__ import annotations

import datetime as _dt
import json
from typing import Any

import numpy as np

import reflectance
from reflectance import get_model, local_cosines

from ._util import as_rng, pixel_grid, subpixel_offsets
from .bundle import SceneBundle
from .cameras import Perspective, as_camera
from .lights import DirectionalLights, PointLights, as_lights
from .noise import apply_noise, as_noise
from .scenes import Scene, get_scene
from .shadows import cast_shadow_mask

__all__ = ["render", "SHADOW_MODES"]

SHADOW_MODES = ("attached", "cast")


def _directional_radiance(model, normals, lights: DirectionalLights, view, device):
    """(K, ...) radiance, or (K, ..., C) for per-channel intensities."""
    e = lights.intensities
    irr = e if e.ndim == 1 else np.ones(len(lights))
    if device is not None:
        import torch

        n = torch.as_tensor(normals, device=device)
        v = view if np.shape(view) == (3,) else torch.as_tensor(view, device=device)
        out = model.radiance(n, torch.as_tensor(lights.directions, device=device), v,
                             torch.as_tensor(irr, device=device)).cpu().numpy()
    else:
        out = model.radiance(normals, lights.directions, view, irr)
    if e.ndim == 2:
        out = out[..., None] * e.reshape((e.shape[0],) + (1,) * (out.ndim - 1) + (e.shape[1],))
    return out


def _point_radiance(model, normals, points, lights: PointLights, view):
    """(K, ...) radiance of near point lights with inverse-square fall-off."""
    e = lights.intensities
    outs = []
    for k, pos in enumerate(lights.positions):
        to_light = pos - points
        d2 = np.maximum((to_light * to_light).sum(-1), 1e-300)
        ci, cr, cp = local_cosines(normals, np.where(d2[..., None] > 0, to_light, 1.0), view)
        active = (ci > 0) & (cr > 0) & (np.abs(normals).sum(-1) > 0)
        f = model.brdf(np.where(active, ci, 1.0), np.where(active, cr, 1.0), cp)
        rad = np.where(active, f * ci / d2, 0.0)
        outs.append(rad * e[k] if e.ndim == 1 else rad[..., None] * e[k])
    return np.stack(outs)


def _geometry(scene: Scene, camera, x, y):
    """``(inside, depth, normals, points, view)`` at image positions x, y."""
    if isinstance(camera, Perspective):
        inside, depth, normals, points = scene.perspective(x, y, camera.K)
        norm = np.linalg.norm(points, axis=-1, keepdims=True)
        view = np.where(inside[..., None] & (norm > 0), -points / np.where(norm > 0, norm, 1),
                        np.array([0.0, 0.0, 1.0]))
        return inside, depth, normals, points, view
    inside, depth, normals = scene.surface(x, y)
    h, w = scene.shape
    points = np.stack([x - (w - 1) / 2.0, (h - 1) / 2.0 - y, np.nan_to_num(depth)], -1)
    return inside, depth, normals, points, None


def _shade(model, lights, normals, points, view, device):
    v = (0.0, 0.0, 1.0) if view is None else view
    if isinstance(lights, PointLights):
        return _point_radiance(model, normals, points, lights, np.asarray(v, dtype=float))
    return _directional_radiance(model, normals, lights, v, device)


def render(scene: Scene | str, model: Any, lights: Any, *, camera: Any = None,
           shadows: str = "attached", supersample: int = 4, noise: Any = None, rng: Any = None,
           device: Any = None) -> SceneBundle:
    """Render ``scene`` with a reflectance ``model`` under ``lights``.

    Parameters
    ----------
    scene : Scene or str
        A scene of :mod:`datasets_synth` (``sphere(...)``, ``from_normals(...)``, ...) or a name
        for :func:`datasets_synth.get_scene` with its defaults.
    model : str or reflectance.ReflectanceModel
        The reflectance model (a name takes the model's defaults).
    lights : DirectionalLights, PointLights or array_like (3,) / (K, 3)
        Directions toward the light (unit irradiance each) or a light set.
    camera : None, Orthographic, Perspective or (3, 3) K
        Orthographic by default.
    shadows : {"attached", "cast"}
        ``"cast"`` adds the height field's cast shadows (directional lights, orthographic).
    supersample : int
        Sub-samples per pixel side on the silhouette (1: none).
    noise : None, float or SensorNoise
        ``0.01`` is Gaussian noise at 1% of the stack's maximum.
    rng : None, int or numpy Generator
        Drives the noise (never global state).
    device : None or torch device
        Shade with torch on this device (for example ``"cuda"``); images come back as numpy.

    Returns
    -------
    SceneBundle

    Examples
    --------
    >>> from datasets_synth import render, sphere
    >>> b = render(sphere((64, 64), 20), "lambert", [0, 0, 1])
    >>> b.images.shape
    (1, 64, 64)
    """
    if isinstance(scene, str):
        scene = get_scene(scene)
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a datasets_synth scene or a scene name, got {scene!r}")
    model = get_model(model)
    lights = as_lights(lights)
    camera = as_camera(camera)
    if shadows not in SHADOW_MODES:
        raise ValueError(f"shadows must be one of {SHADOW_MODES}, got {shadows!r}")
    if isinstance(supersample, bool) or not isinstance(supersample, (int, np.integer)) \
            or supersample < 1:
        raise ValueError(f"supersample must be a positive integer, got {supersample!r}")
    if shadows == "cast" and (isinstance(lights, PointLights) or isinstance(camera, Perspective)):
        raise ValueError("shadows='cast' needs directional lights and an orthographic camera")
    noise = as_noise(noise)
    seed = rng if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) else None
    gen = as_rng(rng)

    h, w = scene.shape
    x, y = pixel_grid((h, w))
    mask, depth, normals, points, view = _geometry(scene, camera, x, y)
    if not mask.any():
        raise ValueError("the scene covers no pixel centre (empty mask)")
    images = _shade(model, lights, normals, points, view, device)

    shadow = None
    if shadows == "cast" and isinstance(lights, DirectionalLights):
        if not np.isfinite(depth[mask]).all():
            raise ValueError("shadows='cast' needs the scene's depth (from_normals without depth)")
        shadow = np.stack([cast_shadow_mask(depth, d) for d in lights.directions])
        images = images * ~shadow.reshape(shadow.shape + (1,) * (images.ndim - 3))

    # Anti-aliased silhouette: coverage from s x s stratified sub-samples; pixels that the
    # silhouette crosses are re-shaded from their covered sub-samples.
    s = int(supersample)
    if scene.analytic and s > 1:
        off = subpixel_offsets(s)
        xs = (x[:, None, :, None] + off[None, None, None, :]).repeat(s, axis=1)
        ys = (y[:, None, :, None] + off[None, :, None, None]).repeat(s, axis=3)
        if isinstance(camera, Perspective):
            sub_in = scene.perspective(xs, ys, camera.K)[0]
        else:
            sub_in = scene.inside(xs, ys)
        coverage = sub_in.mean(axis=(1, 3))
        edge = (coverage > 0) & ~((coverage == 1) & mask)
        if edge.any():
            ei, ej = np.nonzero(edge)
            sx = xs[ei, :, ej, :].reshape(len(ei), s * s)
            sy = ys[ei, :, ej, :].reshape(len(ei), s * s)
            s_in, _, s_n, s_p, s_v = _geometry(scene, camera, sx, sy)
            sub = _shade(model, lights, s_n, s_p, s_v, device)  # (K, n_edge, s*s[, C])
            s_in = s_in.reshape((1,) + s_in.shape + (1,) * (sub.ndim - 3))
            vals = np.where(s_in, sub, 0.0).sum(axis=2) / (s * s)
            if shadow is not None:
                vals = vals * ~shadow[:, ei, ej].reshape(vals.shape[:2] + (1,) * (vals.ndim - 2))
            images[:, ei, ej] = vals
    else:
        coverage = mask.astype(np.float64)

    clean_max = float(np.max(images))
    images = apply_noise(images, noise, gen)
    contour = (scene.perspective_contour(camera.K) if isinstance(camera, Perspective)
               else scene.contour())
    provenance = {
        "library": "sfs-reflectance",
        "version": reflectance.__version__,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "scene": scene.name,
        "scene_params": scene.params(),
        "supersample": s,
        "shadows": shadows,
        "noise": None if noise is None else noise.to_dict(),
        "seed": None if seed is None else int(seed),
        "clean_max": clean_max,
        "device": None if device is None else str(device),
    }
    provenance = json.loads(json.dumps(provenance))  # plain JSON types: lossless round trips
    return SceneBundle(
        images=images, normals=normals, depth=depth, mask=mask, coverage=coverage,
        contour=contour, lights=lights, model=model.to_dict(),
        camera=camera.to_dict(), provenance=provenance)

