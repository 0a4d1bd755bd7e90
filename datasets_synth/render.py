"""The renderer: images from the same reflectance models the solvers use, with exact ground truth.

Interior pixels take ``model.radiance`` at the exact normal of the pixel centre. In a band along
the silhouette of a closed-form scene, every pixel is the mean of the radiance over its square
(background 0), so that ``coverage`` is the exact covered fraction and the image the pixel-area
mean that contour methods assume:

- the pixels whose square the silhouette crosses or nearly touches (found on a 4 x 4 sub-sample
  grid, and one ring of pixels around them) are cut into strips, along the axis closer to the
  silhouette's normal, at the points where the silhouette crosses the square's sides; each strip
  is integrated between the exact points where it crosses the silhouette (bisection, or a root
  finder on the ray's gap under perspective), with a square-root substitution at those ends,
  where the radiance of a smooth rim behaves like the square root of the distance; Gauss-Legendre
  rules of ``supersample`` points across and along the strips;
- the next three rings of pixels inside take 2 x 2 Gauss-Legendre points.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from typing import Any

import numpy as np

import reflectance
from reflectance import get_model, local_cosines

from ._rays import bracketed_root
from ._util import as_rng, pixel_grid, subpixel_offsets
from .bundle import SceneBundle
from .cameras import Perspective, as_camera
from .lights import DirectionalLights, PointLights, as_lights
from .noise import apply_noise, as_noise
from .scenes import Scene, get_scene
from .shadows import cast_shadow_mask, cast_shadow_mask_perspective

__all__ = ["render", "render_memory", "SHADOW_MODES", "RENDER_MEMORY_FRACTION"]

SHADOW_MODES = ("attached", "cast")
#: The share of the physical memory that :func:`render` may plan to use; it refuses more.
RENDER_MEMORY_FRACTION = 0.9

_DETECT = 4  # sub-samples per pixel side that find the pixels the silhouette crosses
_GAUSS_RINGS = 3  # rings of whole pixels inside the strips, averaged on 2 x 2 Gauss points
_SEGMENTS = 4  # in/out tests along a strip side, between which one crossing is located
_BISECTIONS = 54  # halvings of a quarter pixel: below double precision
_CROSS_XTOL = 1e-12  # px: the root finder's tolerance on a crossing (perspective)
_CHUNK = 1 << 21  # radiance values (nodes x lights x channels) shaded per batch
# upper bounds of the peak bytes: per pixel (grid, geometry, mask, the march's rays), per pixel
# and light-channel (the images and the shading's temporaries), the detection grid's block of
# rows, and per value of a band batch (its nodes' geometry and shading)
_BYTES_PIXEL, _BYTES_PIXEL_VALUE, _BYTES_DETECT, _BYTES_NODE_VALUE = 512, 48, 256 << 20, 96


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


def _gauss01(n: int):
    """Gauss-Legendre nodes on [0, 1] and weights summing to 1."""
    u, w = np.polynomial.legendre.leggauss(n)
    return (u + 1) / 2, w / 2


class _Silhouette:
    """The exact in/out test of a scene seen by a camera, and where segments cross it."""

    def __init__(self, scene: Scene, camera):
        if isinstance(camera, Perspective):
            K = camera.K
            self.gap = lambda x, y: scene._silhouette_gap(x, y, K)
            self.inside = lambda x, y: self.gap(x, y) >= 0
        else:
            self.gap = None
            self.inside = scene.inside

    def crossings(self, x0, y0, dx, dy):
        """In/out tests along segments, and their crossings of the silhouette.

        At ``_SEGMENTS + 1`` points of each segment ``(x0, y0) + t (dx, dy)``, ``t`` in [0, 1],
        and the crossing ``t`` of each part whose ends differ (else NaN).
        """
        tk = np.linspace(0.0, 1.0, _SEGMENTS + 1)
        px, py = x0[:, None] + dx[:, None] * tk, y0[:, None] + dy[:, None] * tk
        g = None if self.gap is None else self.gap(px, py)
        ins = self.inside(px, py) if g is None else g >= 0
        cross = np.full((len(x0), _SEGMENTS), np.nan)
        si, sk = np.nonzero(ins[:, :-1] != ins[:, 1:])
        if not si.size:
            return ins, cross
        lo, hi = tk[sk].copy(), tk[sk + 1].copy()
        xs, ys, ex, ey = x0[si], y0[si], dx[si], dy[si]
        if g is None:  # bisection on the exact in/out test
            in_lo = ins[si, sk]
            for _ in range(_BISECTIONS):
                mid = 0.5 * (lo + hi)
                same = self.inside(xs + ex * mid, ys + ey * mid) == in_lo
                lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
            cross[si, sk] = 0.5 * (lo + hi)
        else:
            cross[si, sk] = bracketed_root(
                lambda t, k: self.gap(xs[k] + ex[k] * t, ys[k] + ey[k] * t), lo, hi,
                g[si, sk], g[si, sk + 1], _CROSS_XTOL)[0]
        return ins, cross


def _intervals(ins, cross):
    """The covered intervals ``(strip, a, b)``, ``a < b`` in [-0.5, 0.5], of each strip.

    From its in/out tests and crossings (``t`` in [0, 1]), which alternate.
    """
    ends = np.concatenate([np.where(ins[:, :1], 0.0, np.nan), cross,
                           np.where(ins[:, -1:], 1.0, np.nan)], 1)
    ends = np.take_along_axis(ends, np.argsort(np.isnan(ends), axis=1, kind="stable"), 1)
    a, b = ends[:, 0::2], ends[:, 1::2]
    strip, k = np.nonzero(np.isfinite(a) & np.isfinite(b))
    return strip, a[strip, k] - 0.5, b[strip, k] - 0.5


def _interval_nodes(a, b, n: int):
    """Quadrature nodes (M, n) and weights of the intervals [a, b] in [-0.5, 0.5].

    Gauss-Legendre after the substitution ``t = a + (b - a) u^2`` at an end inside the pixel (a
    silhouette crossing, near which a rim's radiance goes as a square root), ``1 - cos`` at two.
    """
    u, w = _gauss01(n)
    u = u[None, :]
    in_a, in_b = (a > -0.5)[:, None], (b < 0.5)[:, None]
    both, only_a, only_b = in_a & in_b, in_a & ~in_b, ~in_a & in_b
    f = np.where(both, (1 - np.cos(np.pi * u)) / 2,
                 np.where(only_a, u * u, np.where(only_b, 1 - (1 - u) ** 2, u)))
    df = np.where(both, np.pi / 2 * np.sin(np.pi * u),
                  np.where(only_a, 2 * u, np.where(only_b, 2 * (1 - u), 1.0)))
    length = (b - a)[:, None]
    return a[:, None] + length * f, length * df * w


def _sum_by_pixel(vals, weights, pix, n: int):
    """``sum(weights * vals)`` over the nodes of each pixel: (K, M[, C]) -> (K, n[, C]).

    The nodes come grouped by pixel.
    """
    out = np.zeros((vals.shape[0], n) + vals.shape[2:])
    if pix.size:
        if not vals.flags.writeable or vals.dtype != np.float64:
            vals = np.array(vals, dtype=np.float64)
        vals *= weights.reshape((1, -1) + (1,) * (vals.ndim - 2))  # a fresh array: in place
        starts = np.concatenate([[0], np.flatnonzero(np.diff(pix)) + 1])
        out[:, pix[starts]] = np.add.reduceat(vals, starts, axis=1)
    return out


def _strip_pixels(sil: _Silhouette, shade, pi, pj, horiz, s: int):
    """Pixel-area means (K, N[, C]) and exact coverage (N,) of pixels ``(pi, pj)``.

    By strips along x (``horiz``) or y, split where the silhouette crosses the square's sides.
    """
    n = len(pi)

    def xy(p, w, t):  # strip coordinates (across w, along t) of pixel p -> image x, y
        return (np.where(horiz[p], pj[p] + t, pj[p] + w),
                np.where(horiz[p], pi[p] + w, pi[p] + t))

    every, half = np.arange(n), np.full(n, 0.5)
    cuts = [-half[:, None]]
    for side in (-0.5, 0.5):  # where the silhouette crosses the two sides the strips end on
        x0, y0 = xy(every, -half, side)
        x1, y1 = xy(every, half, side)
        cuts.append(sil.crossings(x0, y0, x1 - x0, y1 - y0)[1] - 0.5)
    cuts.append(half[:, None])
    cuts = np.sort(np.concatenate(cuts, 1), axis=1)
    lo, hi = cuts[:, :-1], cuts[:, 1:]
    pp, kk = np.nonzero(np.isfinite(lo) & np.isfinite(hi) & (hi > lo))
    wl, wh = lo[pp, kk], hi[pp, kk]
    gn, gw = _gauss01(s)
    strip_pix = np.repeat(pp, s)
    strip_w = (wl[:, None] + (wh - wl)[:, None] * gn).ravel()
    strip_weight = ((wh - wl)[:, None] * gw).ravel()
    x0, y0 = xy(strip_pix, strip_w, np.full(strip_w.shape, -0.5))
    x1, y1 = xy(strip_pix, strip_w, np.full(strip_w.shape, 0.5))
    strip, a, b = _intervals(*sil.crossings(x0, y0, x1 - x0, y1 - y0))
    coverage = np.bincount(strip_pix[strip], weights=(b - a) * strip_weight[strip], minlength=n)
    if not strip.size:  # no node of this batch is on the surface: the caller fills zeros
        return None, coverage
    t, wt = _interval_nodes(a, b, s)
    xs, ys = xy(strip_pix[strip][:, None], strip_w[strip][:, None], t)
    vals = shade(xs.ravel(), ys.ravel())
    weights = (wt * strip_weight[strip][:, None]).ravel()
    return _sum_by_pixel(vals, weights, np.repeat(strip_pix[strip], s), n), coverage


def _chunk_values(pixels: int, width: int) -> int:
    """Radiance values per band batch: a quarter of the image's, at least ``_CHUNK``."""
    return max(_CHUNK, pixels * width // 4)


def _band(scene: Scene, camera, mask, shade, width: int, s: int):
    """Pixel-area means over the silhouette's band (see the module's docstring).

    Returns ``((i, j), values (K, N[, C]), coverage (N,))``, or None without a silhouette.
    """
    from scipy.ndimage import binary_dilation

    h, w = scene.shape
    off = subpixel_offsets(_DETECT)
    frac = np.zeros((h, w))
    if isinstance(camera, Perspective):  # the grid the perspective contour starts from too
        frac[:] = scene._fine_mask(camera.K).reshape(h, _DETECT, w, _DETECT).mean(axis=(1, 3))
    rows = max(1, (1 << 20) // (w * _DETECT * _DETECT))
    for r0 in range(0, h, rows) if not isinstance(camera, Perspective) else ():
        # the 4 x 4 sub-sample coverage, a block of rows at a time
        ys, xs = np.mgrid[r0:min(h, r0 + rows), 0:w].astype(float)
        sx = (xs[:, None, :, None] + off[None, None, None, :]).repeat(_DETECT, axis=1)
        sy = (ys[:, None, :, None] + off[None, :, None, None]).repeat(_DETECT, axis=3)
        frac[r0:r0 + rows] = scene.inside(sx, sy).mean(axis=(1, 3))
    mixed = ((frac > 0) & (frac < 1)) | ((frac == 1) & ~mask) | ((frac == 0) & mask)
    mixed[:, :-1] |= mask[:, :-1] != mask[:, 1:]
    mixed[:, 1:] |= mask[:, :-1] != mask[:, 1:]
    mixed[:-1] |= mask[:-1] != mask[1:]
    mixed[1:] |= mask[:-1] != mask[1:]
    if not mixed.any():
        return None
    ring = np.ones((3, 3), bool)
    strips = binary_dilation(mixed, ring)
    gauss = binary_dilation(mixed, ring, iterations=1 + _GAUSS_RINGS) & ~strips & mask
    gy, gx = np.gradient(frac)
    sil = _Silhouette(scene, camera)
    si, sj = np.nonzero(strips)
    horiz = np.abs(gx[si, sj]) >= np.abs(gy[si, sj])
    values, coverage = [], []
    chunk = _chunk_values(h * w, width)
    step = max(1, chunk // (2 * s * s * width))  # a crossed pixel has 1-3 s^2 nodes, the rest 0-1
    for k in range(0, len(si), step):
        sl = slice(k, k + step)
        v, c = _strip_pixels(sil, shade, si[sl], sj[sl], horiz[sl], s)
        values.append(v if v is not None else c.size)  # a count: zeros, shaped below
        coverage.append(c)
    gi, gj = np.nonzero(gauss)
    u, _ = _gauss01(2)
    du, dv = np.meshgrid(u - 0.5, u - 0.5)
    step = max(1, chunk // (4 * width))
    for k in range(0, len(gi), step):
        sl = slice(k, k + step)
        xs = (gj[sl, None] + du.ravel()).ravel()
        ys = (gi[sl, None] + dv.ravel()).ravel()
        vals = shade(xs, ys)
        values.append(_sum_by_pixel(vals, np.full(xs.size, 0.25), np.repeat(np.arange(
            len(gi[sl])), 4), len(gi[sl])))
        coverage.append(np.ones(len(gi[sl])))
    like = next((v for v in values if not isinstance(v, int)), None)
    if like is None:  # no node of the band is on the surface: nothing to add to the interior
        return None
    values = [np.zeros(like.shape[:1] + (v,) + like.shape[2:]) if isinstance(v, int) else v
              for v in values]
    return (np.concatenate([si, gi]), np.concatenate([sj, gj])), np.concatenate(values, 1), \
        np.concatenate(coverage)


def render_memory(shape, n_lights: int, supersample: int = 4, channels: int = 1) -> int:
    """An upper estimate of the peak memory of :func:`render`, in bytes.

    Parameters
    ----------
    shape : (H, W)
        The scene's image size.
    n_lights : int
        Number of lights K.
    supersample : int
        As of :func:`render`.
    channels : int
        1 for grey, C for per-channel intensities.

    Returns
    -------
    int
        The per-pixel arrays (grid, geometry, the K x C images and the shading's temporaries),
        the silhouette's detection grid (a block of rows at a time) and one batch of the band's
        quadrature nodes (at least one pixel's, which grows as ``supersample**2``).
    """
    h, w = (int(v) for v in shape)
    width = int(n_lights) * int(channels)
    total = h * w * (_BYTES_PIXEL + _BYTES_PIXEL_VALUE * width)
    if supersample > 1:
        batch = max(_chunk_values(h * w, width), 3 * int(supersample)**2 * width)
        total += _BYTES_DETECT + _BYTES_NODE_VALUE * batch
    return total


def _memory_budget() -> int:
    """Bytes a render may use: RENDER_MEMORY_FRACTION of the physical memory (8 GiB unknown)."""
    try:
        return int(RENDER_MEMORY_FRACTION * os.sysconf("SC_PHYS_PAGES")
                   * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return 8 << 30


def _check_memory(shape, lights, s: int) -> None:
    """Refuse a render whose :func:`render_memory` exceeds the budget, before allocating."""
    e = lights.intensities
    k, c = len(lights), (e.shape[1] if e.ndim == 2 else 1)
    need, budget = render_memory(shape, k, s, c), _memory_budget()
    if need <= budget:
        return
    h, w = shape
    band = need - render_memory(shape, k, 1, c)
    what = (f"supersample={s} (with {k} light(s))" if 2 * band > need else
            f"the scene's shape ({h}, {w}) with {k} light(s)")
    raise ValueError(f"{what} would need about {need / 2**30:.3g} GiB, more than the "
                     f"{budget / 2**30:.3g} GiB a render may use ({RENDER_MEMORY_FRACTION:.0%} "
                     "of this machine's memory); use a smaller shape, fewer lights or a "
                     "smaller supersample")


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
        ``"cast"`` adds the surface's cast shadows (directional lights; the orthographic height
        field's horizon sweep, or with a perspective camera a ray march over the depth map).
    supersample : int
        Gauss-Legendre points along and across the strips of the silhouette's band (see the
        module docstring; ``benchmarks/bench_render_speed.py`` and the tests measure how close
        to the exact pixel means); 1 turns the band off: every pixel is sampled at its centre
        and ``coverage`` is the mask.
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
    _check_memory(scene.shape, lights, int(supersample))
    if shadows == "cast" and isinstance(lights, PointLights):
        raise ValueError("shadows='cast' needs directional lights")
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
        depth = np.where(mask, depth, np.nan)
        if isinstance(camera, Perspective):
            shadow = np.stack([cast_shadow_mask_perspective(depth, camera.K, d)
                               for d in lights.directions])
        else:
            shadow = np.stack([cast_shadow_mask(depth, d) for d in lights.directions])
        # where the centre is in attached shadow, the band's sub-pixel shading decides alone
        shadow &= (images > 0).reshape(shadow.shape + (-1,)).any(-1)
        images = images * ~shadow.reshape(shadow.shape + (1,) * (images.ndim - 3))

    # The silhouette's band: pixel-area means and the exact coverage (see the module docstring).
    s = int(supersample)
    coverage = mask.astype(np.float64)
    if scene.analytic and s > 1:
        def shade(xs, ys):
            _, _, s_n, s_p, s_v = _geometry(scene, camera, xs, ys)
            return _shade(model, lights, s_n, s_p, s_v, device)  # (K, N[, C]); 0 outside

        width = int(np.prod(images.shape[:1] + images.shape[3:]))
        band = _band(scene, camera, mask, shade, width, s)
        if band is not None:
            (bi, bj), vals, cov = band
            if shadow is not None:
                vals = vals * ~shadow[:, bi, bj].reshape(vals.shape[:2] + (1,) * (vals.ndim - 2))
            images[:, bi, bj] = vals
            coverage[bi, bj] = np.clip(cov, 0.0, 1.0)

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

