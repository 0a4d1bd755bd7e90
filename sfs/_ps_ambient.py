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

__all__ = ["check_ambient", "estimate_ambient", "solve_with_ambient", "REFITS"]

_MARGIN = 0.1
# Fewer attached-shadow pixels than this leave a light's offset to the others' median.
_MIN_PIXELS = 20
# The region's edge pixels are left out: a real rim pixel mixes in the background.
_ERODE = 1
REFITS = 2


def check_ambient(ambient):
    """``ambient`` itself, or a ValueError naming it (None or ``"estimate"``)."""
    if ambient is not None and not (isinstance(ambient, str) and ambient == "estimate"):
        raise ValueError(f"ambient must be None or 'estimate', got {ambient!r}")
    return ambient


def estimate_ambient(imgs, mask, normals, valid, L):
    """Per-image offsets (K,) or (K, C) and how many images had attached shadows to read them
    from.

    ``imgs`` (K, H, W) or (K, H, W, C) float, ``normals`` (H, W, 3) and ``valid`` (H, W) of a
    fit, ``L`` (K, 3) unit lights. The offset of an image is the mean of the middle half of
    its values over the valid pixels (``_ERODE`` px in from the region's edge, unless the
    region is too sparse to have one) in attached shadow, ``n . l < -_MARGIN``: as robust as
    the median, and not stuck to the quantisation steps of 8-bit images. An image without
    ``_MIN_PIXELS`` such pixels gets the median of the others' offsets; with none at all every
    offset is 0.
    """
    from scipy.ndimage import binary_erosion
    from scipy.stats import trim_mean

    at = mask & valid
    inner = binary_erosion(at, iterations=_ERODE)
    # A sparse mask (every n-th pixel) is all edge to an erosion, and has no rim to leave out.
    at = inner if inner.sum() >= at.sum() / 2 else at
    shade = L @ normals[at].T < -_MARGIN  # (K, M)
    known = shade.sum(axis=1) >= _MIN_PIXELS
    c = np.zeros((imgs.shape[0],) + imgs.shape[3:])
    if not known.any():
        return c, 0
    vals = imgs[:, at]  # (K, M) or (K, M, C)
    for k in np.flatnonzero(known):
        c[k] = trim_mean(vals[k, shade[k]], 0.25, axis=0)
    c[~known] = np.median(c[known], axis=0)
    return c, int(known.sum())


def _recorded(solve, x):
    """``solve(x)`` and the warnings it raised (re-issued for the last solve only)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = solve(x)
    return res, caught


def solve_with_ambient(solve, imgs, mask, L, t0):
    """``solve(images)`` -> PSResult, then ``REFITS`` times: offsets from the last fit's attached
    shadows, the images less them solved again.

    The result carries ``ambient`` (the offsets its images were less of); its timings are the
    last solve's, with ``ambient`` and ``total`` the seconds since ``t0``. Only the last
    solve's warnings reach the caller.
    """
    res, caught = _recorded(solve, imgs)
    c, known = np.zeros((imgs.shape[0],) + imgs.shape[3:]), 0
    failed = False
    for _ in range(REFITS):
        if not res.success:  # stopped by the callback, or nothing solved: nothing to read
            failed = known == 0
            break
        c_new, k_new = estimate_ambient(imgs, mask, res.normals, res.valid, L)
        if k_new == 0:
            break
        shift = c_new.reshape(c_new.shape[:1] + (1, 1) + c_new.shape[1:]).astype(imgs.dtype)
        res, caught = _recorded(solve, imgs - shift)
        c, known = c_new, k_new
    for w in caught:
        warnings.warn(w.message, w.category, stacklevel=4)
    res.ambient = c
    k = len(c)
    if known == k:
        res.message += f"; ambient offsets estimated (all {k} images from attached shadows)"
    elif known:
        res.message += (f"; ambient offsets estimated ({known} of {k} images from attached "
                        "shadows, the others their median)")
    elif failed:
        res.message += "; ambient not estimated (the first fit did not succeed): 0"
    else:
        res.message += "; ambient not estimated (no image has pixels in attached shadow): 0"
        warnings.warn("ambient='estimate': no image has pixels in attached shadow, so no offset "
                      "could be read; the images were solved as given", RuntimeWarning,
                      stacklevel=4)
    res.timings["ambient"] = time.perf_counter() - t0
    res.timings["total"] = res.time = res.timings["ambient"]
    return res
