"""Cast shadows on a height field, for distant lights (an O(H W) horizon sweep per light).

A pixel ``p`` is in cast shadow when the ray from its surface point toward the light passes below
the surface somewhere: ``Z(p + t l_xy) > Z(p) + t l_z`` for some ``t > 0``. Stepping one pixel at a
time along the light's dominant image axis, the horizon ``H`` (the highest surface point ahead,
less the ray's rise) obeys ``H(p) = max(Z(q), H(q)) - rise`` with ``q`` the next point toward the
light (linear interpolation across the other axis), so one sweep over the columns (or rows)
gives every pixel's horizon.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cast_shadow_mask"]

_LOW = -1e300  # "no surface": never occludes


def _lerp_valid(a: np.ndarray, pos: np.ndarray, *, one_sided: bool) -> np.ndarray:
    """``a`` at fractional indices ``pos`` by linear interpolation.

    Where a neighbour is missing: the other one if ``one_sided`` (for the horizon, a maximum over
    a region), else missing (for the surface: a silhouette pixel's neighbour must not be taken
    for an occluder at a point beyond the silhouette).
    """
    n = a.shape[0]
    i0 = np.floor(pos).astype(int)
    w = pos - i0
    ok0 = (i0 >= 0) & (i0 < n)
    ok1 = (i0 + 1 >= 0) & (i0 + 1 < n)
    a0 = np.where(ok0, a[np.clip(i0, 0, n - 1)], _LOW)
    a1 = np.where(ok1, a[np.clip(i0 + 1, 0, n - 1)], _LOW)
    both = (a0 > _LOW) & (a1 > _LOW)
    return np.where(both, (1 - w) * a0 + w * a1, np.maximum(a0, a1) if one_sided else _LOW)


def cast_shadow_mask(height: np.ndarray, direction, *, tol: float = 1e-6) -> np.ndarray:
    """Pixels in cast shadow of the height field under a distant light.

    Parameters
    ----------
    height : (H, W) float
        Height toward the viewer in pixel units; NaN where there is no surface.
    direction : (3,)
        Unit direction toward the light (camera frame: x right, y up, z toward the viewer).
    tol : float
        Height margin (px) below which a grazing ray does not count as blocked.

    Returns
    -------
    (H, W) bool, True where the surface point is shadowed by another part of the surface.
    """
    z = np.where(np.isfinite(height), height, _LOW)
    lx, ly, lz = (float(c) for c in direction)
    dcol, drow = lx, -ly  # image axes: columns grow with x, rows grow with -y
    if abs(dcol) < 1e-12 and abs(drow) < 1e-12:
        return np.zeros(z.shape, dtype=bool)  # light along the view axis: a height field
    transpose = abs(drow) > abs(dcol)
    if transpose:
        z = z.T
        dcol, drow = drow, dcol
    step = 1 if dcol > 0 else -1
    shift = drow / abs(dcol)  # row change per one-column step toward the light
    rise = lz / abs(dcol)  # ray height gained per step
    h, w = z.shape
    horizon = np.full(z.shape, _LOW)
    cols = range(w - 1, -1, -1) if step > 0 else range(w)
    rows = np.arange(h, dtype=float) + shift
    prev = None
    for c in cols:
        if prev is not None:
            ahead = np.maximum(_lerp_valid(z[:, prev], rows, one_sided=False),
                               _lerp_valid(horizon[:, prev], rows, one_sided=True))
            horizon[:, c] = np.where(ahead > _LOW, ahead - rise, _LOW)
        prev = c
    shadow = (z > _LOW) & (horizon > z + tol)
    return shadow.T if transpose else shadow
