"""Per-image ambient offsets for photometric stereo (``ambient="estimate"``).

A real photograph is rarely the distant point light alone: light that the room sends back, stray
light and a camera's black level add an offset to every image, one per image (it changes with
the light's position when it is the room's reflection of that light). No reflectance model
predicts it, and a fit that takes it for shading bends the normals where the light is grazing.
Where the fitted normal puts a pixel in attached shadow (``n . l < -_MARGIN``, a margin that
survives a normal a few degrees off) the light cannot reach it, so what the image reads there
is the offset: its median over those pixels is the estimate; the images less the offsets are
solved again, ``REFITS`` times.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

__all__ = ["estimate_ambient", "solve_with_ambient", "REFITS"]

_MARGIN = 0.1
# Fewer attached-shadow pixels than this leave a light's offset to the others' median.
_MIN_PIXELS = 20
REFITS = 2


def estimate_ambient(imgs, mask, normals, valid, L):
    """Per-image offsets (K,) or (K, C) and how many images had attached shadows to read them
    from.

    ``imgs`` (K, H, W) or (K, H, W, C) float, ``normals`` (H, W, 3) and ``valid`` (H, W) of a
    fit, ``L`` (K, 3) unit lights. An image without ``_MIN_PIXELS`` valid pixels in attached
    shadow gets the median of the others' offsets; with none at all every offset is 0.
    """
    at = mask & valid
    N = normals[at]
    shade = L @ N.T < -_MARGIN  # (K, M)
    known = shade.sum(axis=1) >= _MIN_PIXELS
    c = np.zeros((imgs.shape[0],) + imgs.shape[3:])
    if not known.any():
        return c, 0
    vals = imgs[:, at]  # (K, M) or (K, M, C)
    for k in np.flatnonzero(known):
        c[k] = np.median(vals[k, shade[k]], axis=0)
    c[~known] = np.median(c[known], axis=0)
    return c, int(known.sum())


def solve_with_ambient(solve, imgs, mask, L):
    """``solve(images)`` -> PSResult, then ``REFITS`` times: offsets from the last fit's attached
    shadows, the images less them solved again. The result carries ``ambient``; its timings
    are the last solve's, with ``ambient`` the seconds of the whole loop."""
    t0 = time.perf_counter()
    res = solve(imgs)
    c, known = np.zeros((imgs.shape[0],) + imgs.shape[3:]), 0
    for _ in range(REFITS):
        if not res.success:  # stopped by the callback, or nothing solved: no offsets to read
            break
        c, known = estimate_ambient(imgs, mask, res.normals, res.valid, L)
        if known == 0:
            break
        res = solve(imgs - c.reshape(c.shape[:1] + (1, 1) + c.shape[1:]))
    res.ambient = c
    if known:
        res.message += (f"; ambient offsets estimated ({known} of {len(c)} images from attached "
                        "shadows, the others their median)")
    else:
        res.message += "; ambient not estimated (no image has pixels in attached shadow): 0"
        warnings.warn("ambient='estimate': no image has pixels in attached shadow, so no offset "
                      "could be read; the images were solved as given", RuntimeWarning,
                      stacklevel=3)
    res.timings["ambient"] = time.perf_counter() - t0
    res.timings["total"] = res.time = res.timings["ambient"]
    return res
