r"""Surfaces with exact depth, normals, silhouettes and occluding contours.

Coordinates follow :mod:`reflectance.conventions`: image coordinates ``(x, y)`` = (column, row)
with pixel centres at integers; the camera frame has X right, Y **up**, Z toward the viewer, so
a surface point seen at image ``(x, y)`` has ``X = x - c_x`` and ``Y = c_y - y`` (pixel units,
orthographic). Depth is the height ``Z`` toward the viewer, in pixels.

Every scene answers ``surface(x, y) -> (inside, depth, normals)`` at any sub-pixel positions (the
renderer supersamples silhouettes with it) and ``contour()``: the occluding contour, where the
surface turns away from the viewer, as a list of ``(N, 2)`` arrays of image ``(x, y)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from reflectance import check_normals

from ._util import as_rng, check_intrinsics, check_shape2

__all__ = [
    "Scene", "AnalyticScene", "DiscreteScene", "sphere", "cylinder", "ellipsoid", "vase", "ripple",
    "peaks", "terrain", "ramp_with_step", "from_depth", "from_normals",
]

_CONTOUR_SPACING = 0.25  # px between consecutive analytic contour points


def _positive(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return v


def _finite(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return v


def _centre(shape, center, name="center") -> tuple[float, float]:
    h, w = shape
    if center is None:
        return (w - 1) / 2.0, (h - 1) / 2.0
    try:
        cx, cy = (float(c) for c in center)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (x, y) image coordinates, got {center!r}") from None
    if not (math.isfinite(cx) and math.isfinite(cy)):
        raise ValueError(f"{name} must be finite, got {center!r}")
    return cx, cy


def _unit_normals(nx, ny, nz):
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    norm = np.where(norm > 0, norm, 1.0)
    return np.stack([nx / norm, ny / norm, nz / norm], axis=-1)


def _clip_curve(points: np.ndarray, shape, closed: bool) -> list[np.ndarray]:
    """Split a sampled curve into the runs that lie inside the image rectangle."""
    h, w = shape
    inside = ((points[:, 0] >= -0.5) & (points[:, 0] <= w - 0.5)
              & (points[:, 1] >= -0.5) & (points[:, 1] <= h - 0.5))
    if inside.all():
        return [points]
    if not inside.any():
        return []
    if closed:  # rotate so that the curve starts outside, keeping runs contiguous
        start = int(np.argmin(inside))
        points, inside = np.roll(points, -start, 0), np.roll(inside, -start)
    runs, cur = [], []
    for p, ok in zip(points, inside, strict=True):
        if ok:
            cur.append(p)
        elif cur:
            runs.append(np.array(cur))
            cur = []
    if cur:
        runs.append(np.array(cur))
    return [r for r in runs if len(r) >= 2]


@dataclass
class Scene:
    """Base class: a named surface over an ``(H, W)`` image."""

    shape: tuple[int, int]
    name: ClassVar[str] = "scene"
    analytic: ClassVar[bool] = True

    def params(self) -> dict[str, Any]:
        """The scene's parameters (JSON-friendly), for provenance."""
        out = {}
        for k, v in self.__dict__.items():
            if k.startswith("_"):
                continue
            out[k] = v.tolist() if isinstance(v, np.ndarray) and v.size <= 16 else (
                f"array{tuple(v.shape)}" if isinstance(v, np.ndarray) else v)
        return out

    def surface(self, x: np.ndarray, y: np.ndarray):
        """``(inside, depth, normals)`` at image positions ``x, y`` (same shape).

        ``depth`` is NaN and ``normals`` zero outside the surface.
        """
        raise NotImplementedError

    def inside(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether image positions ``x, y`` see the surface (cheaper than :meth:`surface`)."""
        return self.surface(x, y)[0]

    def contour(self) -> list[np.ndarray]:
        """The occluding contour: a list of ``(N, 2)`` arrays of image ``(x, y)``."""
        return []

    def perspective(self, u: np.ndarray, v: np.ndarray, K: np.ndarray):
        """``(inside, depth, normals, points)`` under a perspective camera (where supported)."""
        raise ValueError(f"scene {self.name!r} does not support a perspective camera; "
                         "use sphere, from_depth(..., K=K) or from_normals(..., K=K)")

    def perspective_contour(self, K: np.ndarray) -> list[np.ndarray]:
        return []


class AnalyticScene(Scene):
    """A surface known in closed form: ``_eval(X, Y)`` in camera-centred pixel units."""

    _cx: float
    _cy: float

    def _eval(self, X, Y):  # pragma: no cover - abstract
        raise NotImplementedError

    def _inside(self, X, Y):
        return self._eval(X, Y)[0]

    def _to_camera(self, x, y):
        return np.asarray(x, float) - self._cx, self._cy - np.asarray(y, float)

    def surface(self, x, y):
        inside, z, n = self._eval(*self._to_camera(x, y))
        return inside, np.where(inside, z, np.nan), np.where(inside[..., None], n, 0.0)

    def inside(self, x, y):
        return self._inside(*self._to_camera(x, y))

    # -- perspective, for every closed-form surface: the orthographic scene (pixel units) is
    # seen by a pinhole at height f_x above its Z = 0 plane, on the axis through K's principal
    # point, so that the plane Z = 0 projects as in the orthographic image.
    def _ray(self, u, v, K):
        rx = (np.asarray(u, float) - K[0, 2]) / K[0, 0]
        ry = (np.asarray(v, float) - K[1, 2]) / K[1, 1]
        return rx, ry

    def _on_ray(self, tau, rx, ry, K):
        fx = K[0, 0]
        return K[0, 2] + tau * rx * fx, K[1, 2] + tau * ry * fx, fx * (1 - tau)

    def _hit(self, tau, rx, ry, K):
        # The scene is its front surface Z = z(X, Y) >= 0 (what the orthographic view sees);
        # a ray that passes below Z = 0 without meeting it misses (the back half and cut
        # faces, as of the vase, are not modelled).
        x, y, zr = self._on_ray(tau, rx, ry, K)
        inside, z, _ = self._eval(*self._to_camera(x, y))
        return inside & (z >= zr) & (zr >= 0)

    def perspective(self, u, v, K):
        """First intersection of each viewing ray with the front surface: march in steps of
        0.25 px of height from above its highest point down to Z = 0, then bisect the bracket
        (50 steps). The sphere overrides this with its exact ball."""
        K = np.asarray(K, dtype=float)
        fx = K[0, 0]
        rx, ry = self._ray(u, v, K)
        h, w = self.shape
        gx, gy = np.meshgrid(np.linspace(-0.5, w - 0.5, 2 * w), np.linspace(-0.5, h - 0.5,
                                                                            2 * h))
        _, zs, _ = self.surface(gx, gy)  # the height range to march through
        zmax = float(np.nanmax(zs)) if np.isfinite(zs).any() else 0.0
        zmin = float(np.nanmin(zs)) if np.isfinite(zs).any() else 0.0
        span = zmax - zmin
        zmax += 0.05 * span + 1.0
        zmin = 0.0
        t_lo = np.full(rx.shape, 1 - zmax / fx)
        t_hi = np.full(rx.shape, np.nan)
        step = 0.25 / fx
        t = 1 - zmax / fx
        todo = np.ones(rx.shape, bool)
        while t < 1 - zmin / fx and todo.any():
            t += step
            hit = np.zeros(rx.shape, bool)
            hit[todo] = self._hit(np.full(int(todo.sum()), t), rx[todo], ry[todo], K)
            t_hi[hit] = t
            t_lo[todo & ~hit] = t
            todo &= ~hit
        found = np.isfinite(t_hi)
        lo, hi = t_lo[found], t_hi[found]
        rxf, ryf = rx[found], ry[found]
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            hm = self._hit(mid, rxf, ryf, K)
            hi = np.where(hm, mid, hi)
            lo = np.where(hm, lo, mid)
        tau = np.full(rx.shape, np.nan)
        tau[found] = hi
        x, y, _ = self._on_ray(np.where(found, tau, 1.0), rx, ry, K)
        inside, z, normals = self.surface(x, y)
        inside &= found
        depth = np.where(inside, fx * tau, np.nan)  # along the optical axis, pixel units
        pts = np.stack([rx, -ry, -np.ones_like(rx)], -1) * np.where(inside, fx * tau,
                                                                    0.0)[..., None]
        return inside, depth, np.where(inside[..., None], normals, 0.0), pts

    def perspective_contour(self, K):
        """The occluding contour of the perspective view: the silhouette, by marching squares
        on a 4x finer mask, less the parts that are cut edges of the surface (the vase's flat
        ends), which :meth:`_occluding_runs` tells apart. Parts of the rim thinner than about
        1.4 px (the cross-section's radius) fail its grazing test and are left out too."""
        from skimage.measure import find_contours

        h, w = self.shape
        s = 4
        gx, gy = np.meshgrid((np.arange(w * s) + 0.5) / s - 0.5, (np.arange(h * s) + 0.5) / s
                             - 0.5)
        inside = self.perspective(gx, gy, K)[0]
        if inside.all():
            return []
        padded = np.pad(inside.astype(float), 1)
        out = []
        for c in find_contours(padded, 0.5):
            c = c - 1.0
            line = np.stack([(c[:, 1] + 0.5) / s - 0.5, (c[:, 0] + 0.5) / s - 0.5], -1)
            out.extend(self._occluding_runs(line, K, probe=1.0 / s))
        return out

    def _occluding_runs(self, line, K, *, probe, cos_max=0.6, align_min=0.8):
        """The runs of a silhouette polyline (x, y) that are occluding contour: the surface
        ``probe`` px inside is seen at grazing incidence, ``|n . v| < cos_max`` (a smooth
        rim's cross-section of radius R gives about sqrt(2 probe / R) there: R >= 1.4 px at
        0.25 px), with the normal's image-plane part across the polyline (``align_min``), where
        a cut edge shows its surface at a finite angle, or, at its corners, a normal along it."""
        closed = len(line) > 2 and np.allclose(line[0], line[-1])
        p = line[:-1] if closed else line
        if len(p) < 2:
            return []
        # the tangent over +-4 points (about 1 px): marching squares' steps on the 4x grid
        # turn a two-point tangent by up to 45 degrees
        i = np.arange(len(p))
        if closed:
            tang = p[(i + 4) % len(p)] - p[(i - 4) % len(p)]
        else:
            tang = p[np.minimum(i + 4, len(p) - 1)] - p[np.maximum(i - 4, 0)]
        tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-12)
        side = np.stack([-tang[:, 1], tang[:, 0]], -1)  # image x, y (down)
        keep = np.zeros(len(p), bool)
        for sgn in (1.0, -1.0):
            q = p + sgn * probe * side
            inside, _, normals, pts = self.perspective(q[:, 0], q[:, 1], K)
            view = -pts / np.maximum(np.linalg.norm(pts, axis=1, keepdims=True), 1e-300)
            cos = np.abs((normals * view).sum(-1))
            nxy = np.hypot(normals[:, 0], normals[:, 1])
            align = np.abs(normals[:, 0] * side[:, 0] - normals[:, 1] * side[:, 1]) / \
                np.maximum(nxy, 1e-300)
            keep |= inside & (cos < cos_max) & (align > align_min)
        if keep.all():
            return [line]
        if closed:  # start the loop at a dropped point, so that no kept run wraps around
            k0 = int(np.argmin(keep))
            p, keep = np.roll(p, -k0, axis=0), np.roll(keep, -k0)
        runs, start = [], None
        for i, k in enumerate(np.append(keep, False)):
            if k and start is None:
                start = i
            elif not k and start is not None:
                if i - start >= 2:
                    runs.append(p[start:i])
                start = None
        return runs


@dataclass
class _Sphere(AnalyticScene):
    radius: float = 1.0
    center: tuple[float, float] | None = None
    distance: float | None = None
    name: ClassVar[str] = "sphere"

    def __post_init__(self):
        self._cx, self._cy = _centre(self.shape, self.center)
        self.center = (self._cx, self._cy)

    def _inside(self, X, Y):
        return X * X + Y * Y < self.radius**2

    def _eval(self, X, Y):
        r = self.radius
        rho2 = X * X + Y * Y
        inside = rho2 < r * r
        Z = np.sqrt(np.maximum(r * r - rho2, 0.0))
        return inside, Z, np.stack([X / r, Y / r, Z / r], axis=-1)

    def contour(self):
        r = self.radius
        n = max(64, int(math.ceil(2 * math.pi * r / _CONTOUR_SPACING)))
        t = np.linspace(0, 2 * math.pi, n, endpoint=False)
        pts = np.stack([self._cx + r * np.cos(t), self._cy - r * np.sin(t)], axis=-1)
        return _clip_curve(pts, self.shape, closed=True)

    # -- perspective: a ball of 3-D radius R centred on the ray through ``center`` at ``distance``
    def _ball(self, K):
        fx = float(K[0, 0])
        dist = self.distance if self.distance is not None else 20.0 * fx
        ray = np.linalg.solve(K, [self._cx, self._cy, 1.0])  # OpenCV frame: y down, z forward
        c = ray / ray[2] * dist
        R = self.radius * dist / fx
        return c, R

    def perspective(self, u, v, K):
        c, R = self._ball(K)
        d = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T  # ray directions, z = 1
        # |t d - c|^2 = R^2  ->  t^2 (d.d) - 2 t (d.c) + c.c - R^2 = 0 (nearer root)
        a = (d * d).sum(-1)
        b = d @ c
        disc = b * b - a * (c @ c - R * R)
        inside = disc > 0
        t = (b - np.sqrt(np.maximum(disc, 0.0))) / a
        p = t[..., None] * d  # OpenCV frame
        n_cv = (p - c) / R
        flip = np.array([1.0, -1.0, -1.0])  # OpenCV (x right, y down, z forward) -> ours
        normals = np.where(inside[..., None], n_cv * flip, 0.0)
        depth = np.where(inside, p[..., 2], np.nan)
        return inside, depth, normals, p * flip

    def perspective_contour(self, K):
        c, R = self._ball(K)
        # The rim: points of the sphere whose tangent plane holds the camera centre, a circle of
        # radius R sqrt(1 - R^2/|c|^2) about c (1 - R^2/|c|^2) in the plane normal to c.
        dc = float(np.linalg.norm(c))
        centre = c * (1 - R * R / dc**2)
        rad = R * math.sqrt(1 - R * R / dc**2)
        e1 = np.cross(c, [0.0, 1.0, 0.0] if abs(c[1]) < 0.9 * dc else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(c / dc, e1)
        n = max(64, int(math.ceil(2 * math.pi * self.radius / _CONTOUR_SPACING)))
        t = np.linspace(0, 2 * math.pi, n, endpoint=False)[:, None]
        pts = centre + rad * (np.cos(t) * e1 + np.sin(t) * e2)
        uvw = pts @ K.T
        return _clip_curve(uvw[:, :2] / uvw[:, 2:], self.shape, closed=True)


def sphere(shape, radius: float, center=None, *, distance: float | None = None) -> Scene:
    """A sphere of ``radius`` px centred at image ``center`` (default: the image centre).

    Parameters
    ----------
    shape : (H, W)
    radius : float
        Radius in pixels (> 0).
    center : (x, y), optional
        Image coordinates of the centre; ``None`` is ``((W - 1) / 2, (H - 1) / 2)``.
    distance : float, optional
        Perspective only: distance of the centre along its ray (default 20 focal lengths); the
        3-D radius makes the image radius about ``radius``.
    """
    shape = check_shape2(shape)
    dist = None if distance is None else _positive(distance, "distance")
    return _Sphere(shape, _positive(radius, "radius"), center, dist)


@dataclass
class _Cylinder(AnalyticScene):
    radius: float = 1.0
    axis: str = "vertical"
    name: ClassVar[str] = "cylinder"

    def __post_init__(self):
        if self.axis not in ("vertical", "horizontal"):
            raise ValueError(f"axis must be 'vertical' or 'horizontal', got {self.axis!r}")
        self._cx, self._cy = _centre(self.shape, None)

    def _eval(self, X, Y):
        r = self.radius
        s = X if self.axis == "vertical" else Y
        inside = np.abs(s) < r
        Z = np.sqrt(np.maximum(r * r - s * s, 0.0))
        zero = np.zeros_like(s)
        n = [s / r, zero, Z / r] if self.axis == "vertical" else [zero, s / r, Z / r]
        return inside, Z, np.stack(n, axis=-1)

    def contour(self):
        h, w = self.shape
        out = []
        for sgn in (-1.0, 1.0):
            if self.axis == "vertical":
                x0 = self._cx + sgn * self.radius
                if -0.5 <= x0 <= w - 0.5:
                    y = np.arange(-0.5, h - 0.5 + 1e-9, _CONTOUR_SPACING)
                    out.append(np.stack([np.full_like(y, x0), y], -1))
            else:
                y0 = self._cy - sgn * self.radius
                if -0.5 <= y0 <= h - 0.5:
                    x = np.arange(-0.5, w - 0.5 + 1e-9, _CONTOUR_SPACING)
                    out.append(np.stack([x, np.full_like(x, y0)], -1))
        return out


def cylinder(shape, radius: float, axis: str = "vertical") -> Scene:
    """A cylinder of ``radius`` px whose axis runs through the image centre.

    ``axis="vertical"`` runs along the columns' direction (the contour is two vertical lines
    ``x = c_x -+ radius``); ``"horizontal"`` along the rows.
    """
    return _Cylinder(check_shape2(shape), _positive(radius, "radius"), axis)


@dataclass
class _Ellipsoid(AnalyticScene):
    radii: tuple[float, float, float] = (1.0, 1.0, 1.0)
    center: tuple[float, float] | None = None
    name: ClassVar[str] = "ellipsoid"

    def __post_init__(self):
        self._cx, self._cy = _centre(self.shape, self.center)
        self.center = (self._cx, self._cy)

    def _eval(self, X, Y):
        a, b, c = self.radii
        q = (X / a) ** 2 + (Y / b) ** 2
        inside = q < 1
        Z = c * np.sqrt(np.maximum(1 - q, 0.0))
        return inside, Z, _unit_normals(X / a**2, Y / b**2, Z / c**2)

    def contour(self):
        a, b, _ = self.radii
        perim = math.pi * (3 * (a + b) - math.sqrt((3 * a + b) * (a + 3 * b)))  # Ramanujan
        n = max(64, int(math.ceil(perim / _CONTOUR_SPACING)))
        t = np.linspace(0, 2 * math.pi, n, endpoint=False)
        pts = np.stack([self._cx + a * np.cos(t), self._cy - b * np.sin(t)], axis=-1)
        return _clip_curve(pts, self.shape, closed=True)


def ellipsoid(shape, radii=None, center=None) -> Scene:
    """An axis-aligned ellipsoid with semi-axes ``radii = (a, b, c)`` px along X, Y, Z.

    Default: ``(0.4 W, 0.3 H, 0.3 min(H, W))``.
    """
    shape = check_shape2(shape)
    h, w = shape
    if radii is None:
        radii = (0.4 * w, 0.3 * h, 0.3 * min(h, w))
    try:
        radii = tuple(_positive(r, "radii") for r in radii)
    except TypeError:
        raise ValueError(f"radii must be three positive numbers, got {radii!r}") from None
    if len(radii) != 3:
        raise ValueError(f"radii must be three positive numbers, got {radii!r}")
    return _Ellipsoid(shape, radii, center)


# The classic vase of the shape-from-shading survey (Zhang, Tsai, Cryer & Shah, PAMI 1999):
# z = sqrt(f(y)^2 - x^2), f(y) = 0.15 - 0.1 y (6y + 1)^2 (y - 1)^2 (3y - 2)^2, |x| <= f(y),
# 0 <= y <= 1, scaled isotropically to the image.
_VASE_F = np.polynomial.Polynomial([0.15]) - 0.1 * (
    np.polynomial.Polynomial([0, 1]) * np.polynomial.Polynomial([1, 6]) ** 2
    * np.polynomial.Polynomial([-1, 1]) ** 2 * np.polynomial.Polynomial([-2, 3]) ** 2)
_VASE_DF = _VASE_F.deriv()


@dataclass
class _Vase(AnalyticScene):
    height: float = 1.0
    name: ClassVar[str] = "vase"

    def __post_init__(self):
        self._cx, self._cy = _centre(self.shape, None)

    def _vase_coords(self, X, Y):
        s = self.height
        return X / s, Y / s + 0.5

    def _eval(self, X, Y):
        s = self.height
        xv, yv = self._vase_coords(X, Y)
        f = _VASE_F(yv)
        inside = (yv >= 0) & (yv <= 1) & (np.abs(xv) < f)
        g = np.sqrt(np.maximum(f * f - xv * xv, 0.0))
        # n ~ (-dz/dX, -dz/dY, 1) with z = s g: dg/dx = -x/g, dg/dy = f f'/g -> n ~ (x, -f f', g)
        return inside, s * g, _unit_normals(xv, -f * _VASE_DF(yv), g)

    def contour(self):
        n = max(64, int(math.ceil(2 * self.height / _CONTOUR_SPACING)))
        yv = np.linspace(0.0, 1.0, n)
        f = _VASE_F(yv)
        out = []
        for sgn in (-1.0, 1.0):
            pts = np.stack([self._cx + sgn * self.height * f,
                            self._cy - self.height * (yv - 0.5)], -1)
            out.extend(_clip_curve(pts, self.shape, closed=False))
        return out


def vase(shape, height: float | None = None) -> Scene:
    """The classic SfS-survey vase, ``height`` px tall (default 0.9 H), centred.

    The occluding contour is the two side profiles ``x = -+ f(y)``; the flat cuts at the top and
    bottom are silhouette edges, not occluding contours.
    """
    shape = check_shape2(shape)
    height = 0.9 * shape[0] if height is None else _positive(height, "height")
    return _Vase(shape, height)


@dataclass
class _HeightField(AnalyticScene):
    """A full-frame height field ``Z = h(X, Y)`` given with its exact gradient."""

    def __post_init__(self):
        self._cx, self._cy = _centre(self.shape, None)

    def _h(self, X, Y):  # -> (Z, dZ/dX, dZ/dY)
        raise NotImplementedError

    def _inside(self, X, Y):
        return np.ones(np.shape(X), dtype=bool)

    def _eval(self, X, Y):
        z, p, q = self._h(X, Y)
        return self._inside(X, Y), z, _unit_normals(-p, -q, np.ones_like(z))

    def perspective(self, u, v, K):
        """Ray intersection by Newton's method on tau - 1 + h(x(tau), y(tau)) / f_x (exact
        gradient), from the plane Z = 0; 60 steps at most, checked converged."""
        K = np.asarray(K, dtype=float)
        fx = K[0, 0]
        rx, ry = self._ray(u, v, K)
        tau = np.ones(rx.shape)
        for _ in range(60):
            x, y, _ = self._on_ray(tau, rx, ry, K)
            z, p, q = self._h(*self._to_camera(x, y))
            # d/dtau of h(x(tau), y(tau)) = p dX/dtau + q dY/dtau, X = x - cx, Y = cy - y
            g = tau - 1 + z / fx
            dg = 1 + (p * rx * fx - q * ry * fx) / fx
            delta = g / np.where(np.abs(dg) > 1e-12, dg, 1e-12)
            tau = tau - delta
            if np.max(np.abs(delta)) < 1e-15:
                break
        x, y, zr = self._on_ray(tau, rx, ry, K)
        inside, z, normals = self.surface(x, y)
        if not np.allclose(z, zr, atol=1e-6):
            raise ValueError("perspective ray intersection did not converge (a ray grazes "
                             "the surface); use a longer focal length")
        pts = np.stack([rx, -ry, -np.ones_like(rx)], -1) * (fx * tau)[..., None]
        return inside, fx * tau, normals, pts

    def perspective_contour(self, K):
        return []  # the whole frame: no occluding contour


@dataclass
class _Ripple(_HeightField):
    amplitude: float = 1.0
    wavelength: float = 1.0
    name: ClassVar[str] = "ripple"

    def _h(self, X, Y):
        k = 2 * math.pi / self.wavelength
        a = self.amplitude
        return (a * np.sin(k * X) * np.cos(k * Y), a * k * np.cos(k * X) * np.cos(k * Y),
                -a * k * np.sin(k * X) * np.sin(k * Y))


def ripple(shape, amplitude: float | None = None, wavelength: float | None = None) -> Scene:
    """Sinusoids ``Z = A sin(2 pi X / L) cos(2 pi Y / L)`` over the whole frame.

    Defaults: ``L = min(H, W) / 3`` and ``A = L / (4 pi)`` (slopes up to 0.5 along an axis).
    """
    shape = check_shape2(shape)
    L = min(shape) / 3.0 if wavelength is None else _positive(wavelength, "wavelength")
    A = L / (4 * math.pi) if amplitude is None else _positive(amplitude, "amplitude")
    return _Ripple(shape, A, L)


@dataclass
class _Peaks(_HeightField):
    amplitude: float = 1.0
    name: ClassVar[str] = "peaks"

    def _h(self, X, Y):
        s = 6.0 / min(self.shape)  # MATLAB's peaks on [-3, 3] over the shorter side
        x, y = X * s, Y * s
        e1 = np.exp(-x * x - (y + 1) ** 2)
        e2 = np.exp(-x * x - y * y)
        e3 = np.exp(-((x + 1) ** 2) - y * y)
        u = x / 5 - x**3 - y**5
        z = 3 * (1 - x) ** 2 * e1 - 10 * u * e2 - e3 / 3
        zx = (3 * (-2 * (1 - x) - 2 * x * (1 - x) ** 2) * e1
              - 10 * (1 / 5 - 3 * x * x - 2 * x * u) * e2 + 2 * (x + 1) * e3 / 3)
        zy = (-6 * (1 - x) ** 2 * (y + 1) * e1 - 10 * (-5 * y**4 - 2 * y * u) * e2
              + 2 * y * e3 / 3)
        a = self.amplitude
        return a * z, a * s * zx, a * s * zy


def peaks(shape, amplitude: float | None = None) -> Scene:
    """MATLAB's ``peaks`` on [-3, 3] over the shorter side, times ``amplitude`` px.

    Default amplitude ``min(H, W) / 30`` (slopes up to about 1.5).
    """
    shape = check_shape2(shape)
    a = min(shape) / 30.0 if amplitude is None else _positive(amplitude, "amplitude")
    return _Peaks(shape, a)


@dataclass
class _Terrain(_HeightField):
    rms_slope: float = 0.5
    scale: float = 1.0
    seed: Any = None
    _k: np.ndarray = field(default=None, repr=False)
    _amp: np.ndarray = field(default=None, repr=False)
    _phase: np.ndarray = field(default=None, repr=False)
    name: ClassVar[str] = "terrain"

    def __post_init__(self):
        super().__post_init__()
        rng = as_rng(self.seed)
        n = 96
        # Wave vectors with wavelengths in [scale / 4, 2 scale], amplitude ~ wavelength (1/f
        # spectrum); the field's RMS slope is then set exactly.
        lam = np.exp(rng.uniform(np.log(self.scale / 4), np.log(2 * self.scale), n))
        ang = rng.uniform(0, 2 * math.pi, n)
        k = 2 * math.pi / lam
        self._k = np.stack([k * np.cos(ang), k * np.sin(ang)], -1)
        amp = lam * rng.rayleigh(1.0, n)
        rms = math.sqrt(0.5 * np.sum((amp * k) ** 2))  # sqrt(<|grad|^2>)
        self._amp = amp * self.rms_slope / rms
        self._phase = rng.uniform(0, 2 * math.pi, n)

    def _h(self, X, Y):
        z = np.zeros(np.shape(X))
        p = np.zeros(np.shape(X))
        q = np.zeros(np.shape(X))
        for (kx, ky), a, ph in zip(self._k, self._amp, self._phase, strict=True):
            arg = kx * X + ky * Y + ph
            z += a * np.cos(arg)
            s = -a * np.sin(arg)
            p += s * kx
            q += s * ky
        return z, p, q

    def params(self):
        return {"shape": self.shape, "rms_slope": self.rms_slope, "scale": self.scale,
                "seed": self.seed if isinstance(self.seed, int) else None}


def terrain(shape, *, rms_slope: float = 0.5, scale: float | None = None, rng=None) -> Scene:
    """A smooth random height field: 96 random plane waves, exact normals.

    Parameters
    ----------
    rms_slope : float
        Root-mean-square of ``|grad Z|`` over the field.
    scale : float, optional
        Typical wavelength in px (default ``min(H, W) / 4``).
    rng : int or numpy Generator
        Drives the waves (reproducible by seed).
    """
    shape = check_shape2(shape)
    scale = min(shape) / 4.0 if scale is None else _positive(scale, "scale")
    if isinstance(rng, np.random.Generator):
        rng = rng.integers(2**63)
    as_rng(rng)  # validates
    return _Terrain(shape, _positive(rms_slope, "rms_slope"), scale, rng)


@dataclass
class _RampStep(_HeightField):
    slope: float = 0.2
    step: float = 1.0
    name: ClassVar[str] = "ramp_with_step"

    def _h(self, X, Y):
        z = self.slope * X + self.step * (X > 0)
        return z, np.full(np.shape(X), self.slope), np.zeros(np.shape(X))


def ramp_with_step(shape, slope: float = 0.2, step: float | None = None) -> Scene:
    """A tilted plane ``Z = slope X`` with a depth step of ``step`` px at ``X = 0``.

    For discontinuity-preserving integration: the normals are those of the plane everywhere, and
    the depth jumps between the columns either side of the image centre. Default step ``0.1 W``.
    """
    shape = check_shape2(shape)
    step = 0.1 * shape[1] if step is None else _finite(step, "step")
    return _RampStep(shape, _finite(slope, "slope"), step)


# --------------------------------------------------------------------------- users' data
@dataclass
class DiscreteScene(Scene):
    """A scene given per pixel (users' depth or normals, real ground truth)."""

    normals: np.ndarray = None
    mask: np.ndarray = None
    depth: np.ndarray = None
    K: np.ndarray | None = None
    name: ClassVar[str] = "discrete"
    analytic: ClassVar[bool] = False

    def surface(self, x, y):
        h, w = self.shape
        j = np.clip(np.rint(np.asarray(x)).astype(int), 0, w - 1)
        i = np.clip(np.rint(np.asarray(y)).astype(int), 0, h - 1)
        inside = self.mask[i, j]
        return inside, self.depth[i, j], self.normals[i, j]

    def contour(self):
        from skimage.measure import find_contours

        padded = np.pad(self.mask.astype(float), 1)
        return [c[:, ::-1] - 1.0 for c in find_contours(padded, 0.5) if len(c) >= 2]

    def perspective(self, u, v, K):
        inside, depth, normals = self.surface(u, v)
        pts = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T
        pts = pts * np.where(np.isfinite(depth), depth, 1.0)[..., None]
        return inside, depth, normals, pts * np.array([1.0, -1.0, -1.0])

    def perspective_contour(self, K):
        return self.contour()

    def params(self):
        return {"shape": self.shape, "pixels": int(self.mask.sum()),
                "has_depth": bool(np.isfinite(self.depth).any()),
                "K": None if self.K is None else np.asarray(self.K).tolist()}


def _check_mask(mask, shape, name="mask"):
    m = np.asarray(mask)
    if m.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {m.shape}")
    if m.dtype != bool:
        if not np.issubdtype(m.dtype, np.number) or not np.all(np.isfinite(m)):
            raise ValueError(f"{name} must be boolean (or 0/1 numbers)")
        m = m != 0
    if not m.any():
        raise ValueError(f"{name} is empty (no pixel inside)")
    return m


def _check_K(K):
    return None if K is None else check_intrinsics(K)


def _normals_from_depth(depth, mask, pixel_size, K):
    """Normals of a depth map by central differences inside the mask (one-sided at its edge)."""
    h, w = depth.shape
    if K is None:
        pts = np.stack([np.broadcast_to(np.arange(w) * pixel_size, (h, w)),
                        np.broadcast_to(-np.arange(h)[:, None] * pixel_size, (h, w)),
                        depth], -1)
    else:
        v, u = np.mgrid[0:h, 0:w].astype(float)
        rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T
        pts = rays * depth[..., None] * np.array([1.0, -1.0, -1.0])
    valid = mask & np.isfinite(depth)

    def diff(axis):
        fwd = np.roll(pts, -1, axis) - pts
        bwd = pts - np.roll(pts, 1, axis)
        vf = np.roll(valid, -1, axis) & valid
        vb = np.roll(valid, 1, axis) & valid
        if axis == 1:
            vf[:, -1] = False
            vb[:, 0] = False
        else:
            vf[-1] = False
            vb[0] = False
        d = np.where((vf & vb)[..., None], 0.5 * (fwd + bwd),
                     np.where(vf[..., None], fwd, np.where(vb[..., None], bwd, np.nan)))
        return d

    dx = diff(1)  # along +x (columns)
    dy = -diff(0)  # along +y (up = rows decreasing)
    n = np.cross(dx, dy)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    ok = valid & np.isfinite(norm[..., 0]) & (norm[..., 0] > 0)
    n = np.where(ok[..., None], n / np.where(norm > 0, norm, 1), 0.0)
    return n, ok


def from_depth(depth, mask=None, pixel_size: float = 1.0, *, K=None) -> Scene:
    """Wrap a depth map: normals by finite differences (central inside, one-sided at the edge).

    Parameters
    ----------
    depth : array_like (H, W)
        Orthographic: height toward the viewer, in the units of ``pixel_size``. Perspective (with
        ``K``): distance along the optical axis. NaN marks missing pixels.
    mask : array_like (H, W) bool, optional
        Default: where ``depth`` is finite.
    pixel_size : float
        Orthographic pixel pitch in depth units. Depth is stored in pixel units (depth /
        pixel_size), the renderer's unit.
    K : (3, 3), optional
        Intrinsics for a perspective depth map.
    """
    d = np.asarray(depth, dtype=float)
    if d.ndim != 2 or d.size == 0:
        raise ValueError(f"depth must be a non-empty (H, W) array, got shape {d.shape}")
    ps = _positive(pixel_size, "pixel_size")
    m = _check_mask(np.isfinite(d) if mask is None else mask, d.shape)
    if not np.all(np.isfinite(d[m])):
        raise ValueError("depth must be finite inside the mask")
    K = _check_K(K)
    if K is not None and np.any(d[m] <= 0):
        raise ValueError("depth must be positive (distance along the optical axis) with K")
    n, ok = _normals_from_depth(d, m, ps, K)
    m = m & ok
    if not m.any():
        raise ValueError("mask is empty after removing pixels without neighbours")
    z = np.where(m, d / ps if K is None else d, np.nan)
    return DiscreteScene(d.shape, normals=n, mask=m, depth=z, K=K)


def from_normals(normals, mask=None, *, depth=None, K=None) -> Scene:
    """Wrap a normal map (for example DiLiGenT's ground truth) with its mask.

    Parameters
    ----------
    normals : array_like (H, W, 3)
        Unit normals in the camera frame of :mod:`reflectance.conventions` inside the mask.
    mask : array_like (H, W) bool, optional
        Default: where the normals are non-zero.
    depth : array_like (H, W), optional
        Depth, if known (cast shadows need it); NaN otherwise.
    K : (3, 3), optional
        Intrinsics, for a perspective view direction per pixel.
    """
    n = np.asarray(normals, dtype=float)
    if n.ndim != 3 or n.shape[-1] != 3 or n.shape[0] == 0 or n.shape[1] == 0:
        raise ValueError(f"normals must have shape (H, W, 3), got {n.shape}")
    shape = n.shape[:2]
    if mask is None:
        mask = np.isfinite(n).all(-1) & (np.abs(np.nan_to_num(n)).sum(-1) > 0)
    m = _check_mask(mask, shape)
    check_normals(n[m], "normals", allow_zero=False)
    n = np.where(m[..., None], n, 0.0)
    if depth is None:
        z = np.full(shape, np.nan)
    else:
        z = np.asarray(depth, dtype=float)
        if z.shape != shape:
            raise ValueError(f"depth must have shape {shape}, got {z.shape}")
        z = np.where(m, z, np.nan)
    return DiscreteScene(shape, normals=n, mask=m, depth=z, K=_check_K(K))


_SCENES = {
    "sphere": sphere, "cylinder": cylinder, "ellipsoid": ellipsoid, "vase": vase,
    "ripple": ripple, "peaks": peaks, "terrain": terrain, "ramp_with_step": ramp_with_step,
}


def available_scenes() -> tuple[str, ...]:
    """Names accepted by :func:`get_scene`."""
    return tuple(sorted(_SCENES))


def get_scene(name: str, shape=(128, 128), **params) -> Scene:
    """A named scene: ``get_scene("sphere", shape=(160, 160), radius=60)``.

    Size-like parameters default to fractions of the image (sphere and cylinder radius:
    0.4 min(H, W)).
    """
    key = str(name).strip().lower().replace("-", "_")
    if key not in _SCENES:
        raise ValueError(f"unknown scene {name!r}; available: {', '.join(available_scenes())}")
    if key in ("sphere", "cylinder") and "radius" not in params:
        params["radius"] = 0.4 * min(check_shape2(shape))
    try:
        return _SCENES[key](shape, **params)
    except TypeError as exc:
        raise ValueError(f"bad parameters for scene {key!r}: {exc}") from None
