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

__all__ = ["cast_shadow_mask", "cast_shadow_mask_perspective"]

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


def _bilinear(z: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``z`` (H, W) at columns ``u`` and rows ``v`` by bilinear interpolation.

    NaN where any of the four neighbours is missing or outside (no surface there to block a ray).
    """
    h, w = z.shape
    i0, j0 = np.floor(v).astype(int), np.floor(u).astype(int)
    ok = (i0 >= 0) & (j0 >= 0) & (i0 + 1 < h) & (j0 + 1 < w)
    i0, j0 = np.where(ok, i0, 0), np.where(ok, j0, 0)
    a, b = v - i0, u - j0
    out = ((1 - a) * ((1 - b) * z[i0, j0] + b * z[i0, j0 + 1])
           + a * ((1 - b) * z[i0 + 1, j0] + b * z[i0 + 1, j0 + 1]))
    return np.where(ok, out, np.nan)


def cast_shadow_mask_perspective(depth: np.ndarray, K, direction, *,
                                 tol: float = 1e-6) -> np.ndarray:
    """Pixels in cast shadow under a distant light, for a depth map seen by a pinhole camera.

    Each surface point ``X = z K^-1 [u, v, 1]`` (OpenCV's frame) marches toward the light, about
    one pixel of image motion per step, until its ray leaves the object's bounding box or comes
    nearer the camera than the nearest surface point; it is shadowed where the ray passes
    behind the visible surface (its distance along the optical axis exceeds the depth map's,
    bilinear, at the ray's image position) by more than ``tol`` relative.

    Parameters
    ----------
    depth : (H, W) float
        Distance along the optical axis (> 0); NaN where there is no surface.
    K : (3, 3)
        Intrinsics.
    direction : (3,)
        Unit direction toward the light in the library's camera frame (x right, y up, z toward
        the viewer).
    tol : float
        Relative depth margin below which a grazing ray does not count as blocked.

    Returns
    -------
    (H, W) bool, True where the surface point is shadowed by another part of the surface.
    """
    z = np.asarray(depth, dtype=float)
    K = np.asarray(K, dtype=float)
    surf = np.isfinite(z)
    shadow = np.zeros(z.shape, dtype=bool)
    if not surf.any():
        return shadow
    rows, cols = np.nonzero(surf)
    r0, r1, c0, c1 = rows.min(), rows.max(), cols.min(), cols.max()
    zmin = float(z[surf].min())
    lc = np.array([direction[0], -direction[1], -direction[2]], dtype=float)  # OpenCV frame
    lc /= np.linalg.norm(lc)
    X = np.stack([cols, rows, np.ones_like(cols)], -1).astype(float) @ np.linalg.inv(K).T
    X *= z[rows, cols][:, None]
    fx, fy = K[0, 0], K[1, 1]
    idx = np.arange(rows.size)
    t = np.zeros(rows.size)
    for _ in range(2 * (r1 - r0 + c1 - c0) + 8):  # at least a pixel of motion per step
        if idx.size == 0:
            break
        Q = X[idx] + t[idx, None] * lc
        # Image velocity of the ray point per unit of t; a step moves it by about a pixel.
        qz = Q[:, 2]
        speed = np.hypot(fx * (lc[0] * qz - Q[:, 0] * lc[2]),
                         fy * (lc[1] * qz - Q[:, 1] * lc[2])) / (qz * qz)
        moving = speed > 1e-12
        idx, speed = idx[moving], speed[moving]
        t[idx] += 1.0 / speed
        Q = X[idx] + t[idx, None] * lc
        qz = Q[:, 2]
        front = qz > 0
        p = Q @ K.T
        u = p[:, 0] / np.where(front, p[:, 2], 1.0)
        v = p[:, 1] / np.where(front, p[:, 2], 1.0)
        inside = front & (qz >= zmin * (1 - tol)) & (u >= c0) & (u <= c1) & (v >= r0) & \
            (v <= r1)
        idx, u, v, qz = idx[inside], u[inside], v[inside], qz[inside]
        zs = _bilinear(z, u, v)
        blocked = np.isfinite(zs) & (qz > zs * (1 + tol))
        shadow[rows[idx[blocked]], cols[idx[blocked]]] = True
        idx = idx[~blocked]
    return shadow
