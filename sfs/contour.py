r"""Occluding-contour localisation: a sub-pixel refinement stage that knows the reflectance.

``refine_occluding_contour(image, mask, *, model, light)`` starts from a coarse silhouette (a
threshold, a segmentation, or polylines) and fits, across the contour, the brightness that the
model predicts for a smooth surface turning away from the viewer.

Local model (one per profile). At a point of an occluding contour with outward image normal
``u`` the surface normal is perpendicular to the view ``v``. Inside, at distance ``d`` from the
contour along ``-u``, a surface whose normal section has radius of curvature ``R`` has the
normal

.. math:: n(d) = (1 - x)\, u + \sqrt{1 - (1 - x)^2}\; v, \qquad x = d / R,

(exact for a sphere or a cylinder; to first order for any smooth surface), so the radiance
across the contour is the one-dimensional profile :math:`g(d) = a\, f_u(d / R)` with
:math:`f_u = ` ``model.radiance(n(d), light, view, irradiance)`` and ``a`` the albedo scale,
and ``b``, the background level, outside. Near the contour of a smooth dielectric
:math:`f_u` falls to zero over about 10% of ``R`` (Wolff 1994: the exit Fresnel factor vanishes
at grazing view), which is why thresholds and edge detectors place the contour inside.

Image formation, modelled exactly: a pixel value is the mean of the radiance over the pixel's
square (the renderer's and a sensor's anti-aliasing), optionally convolved with a point-spread
function. Across a locally straight contour, the square projects onto ``u`` as a trapezoid, the
convolution of boxes of widths :math:`|u_x|` and :math:`|u_y|`, so the pixel value is a second
difference of the second antiderivative of ``g`` -- computed from tables of
:math:`f_u, \int f_u, \iint f_u` over ``(direction of u, x)`` with cubic Hermite interpolation;
the background's share is closed-form. A Gaussian PSF adds quadrature nodes along ``u`` (a
uniform rule, at most 0.5 px apart); a kernel array (a true convolution kernel, as
``scipy.ndimage.convolve``; flip one meant for ``cv2.filter2D``) adds its taps, projected onto
``u``.

Sampling. The profile of a contour point is made of the pixels whose centres lie in a strip
along its normal (``width`` px wide, from ``length`` px inside to ``search`` px outside the
current contour), each at its exact sub-pixel position along the normal (corrected for the
contour's curvature). No interpolation of the image: interpolating would blur the profile by
an amount that depends on the sub-pixel phase, which the model would then have to undo.

Fit. Per profile, the contour offset ``s0``, ``log R``, ``a`` and ``b`` by Levenberg-Marquardt
(all profiles at once, batched 4 x 4 systems) on Huber-weighted residuals (iteratively
reweighted: outliers, clutter in the background), started at the outermost crossing of 5% of
the profile's contrast and a small grid of offsets and radii; a second pass re-centres the
strips that moved or turned on the refined contour with its normals. A point is kept
("trusted") where the fit converged inside its search range, the fitted profile is lit enough
(its contrast at least ``min_contrast`` of the image's bright level), the offset's standard
error is at most ``max_sigma`` px, and the profile's residual is not an outlier among the
profiles' (at most 4 times their median, or 0.2% of the bright level).

Coordinates: points are (x, y) = (column, row) with pixel centres at integers (DESIGN.md,
:mod:`sfs.conventions`); normals are unit vectors in the same (x, y) frame, pointing out of the
object (the camera frame's ``(u_x, -u_y, 0)``).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter1d, map_coordinates, maximum_filter1d

from reflectance import get_model
from reflectance._validation import unit_directions

from ._checks import as_float_image, as_mask

__all__ = ["refine_occluding_contour", "ContourResult"]

_NT = 513  # table nodes in t = sqrt(x), x = d / R in [0, 1]
_NPHI = 181  # table rows over the direction of u (2 degrees apart)
_W2_MIN = 0.05  # narrowest box of the pixel footprint (a box of width 0 is the limit)


@dataclass
class ContourResult:
    """Refined occluding contour: only the points whose profile is lit enough to be trusted.

    ``points`` (N, 2) image (x, y); ``normals`` (N, 2) outward unit normals in (x, y);
    ``radius`` (N,) radius of curvature of the surface's normal section, px; ``confidence``
    (N,) in (0, 1], ``1 / (1 + (sigma / 0.1 px)^2)``; ``sigma`` (N,) standard error of the
    offset, px; ``albedo`` (N,) the fitted scale of ``model.radiance``; ``background`` (N,);
    ``offset`` (N,) signed move from the coarse contour along the normal, px (positive:
    outward); ``curve`` (N,) index of the coarse curve each point refines; ``mask`` the refined
    mask (pixel centres inside the refined contour; None for open polylines); ``profiles``
    the number of contour samples fitted, of which ``len(points)`` were trusted; ``history``
    one entry per pass (strips fitted, iterations, median offset).
    """

    points: np.ndarray
    normals: np.ndarray
    radius: np.ndarray
    confidence: np.ndarray
    sigma: np.ndarray
    albedo: np.ndarray
    background: np.ndarray
    offset: np.ndarray
    curve: np.ndarray
    mask: np.ndarray | None
    profiles: int
    success: bool
    message: str
    iterations: int
    time: float
    history: list = field(default_factory=list)


# ----------------------------------------------------------------------------- input
def _grey(image) -> np.ndarray:
    img = np.asarray(as_float_image(image, "image"), dtype=np.float64)
    if img.ndim == 3 and img.shape[-1] in (3, 4):
        img = img[..., :3].mean(-1)
    if img.ndim != 2 or min(img.shape) < 3:
        raise ValueError(f"image must be (H, W) or (H, W, 3) with H, W >= 3, got shape "
                         f"{np.shape(image)}")
    if not np.all(np.isfinite(img)):
        raise ValueError("image must be finite (found NaN or inf)")
    return img


def _check_psf(psf):
    if psf is None:
        return None
    if np.ndim(psf) == 0:
        s = float(psf)
        if not (math.isfinite(s) and s >= 0):
            raise ValueError(f"psf must be a Gaussian sigma >= 0 (px) or a 2-D kernel, got {psf!r}")
        return s if s > 0 else None
    k = np.asarray(psf, dtype=np.float64)
    if k.ndim != 2 or k.shape[0] % 2 == 0 or k.shape[1] % 2 == 0:
        raise ValueError(f"psf kernel must be a 2-D array of odd sides, got shape {k.shape}")
    if not np.all(np.isfinite(k)) or np.any(k < 0) or k.sum() <= 0:
        raise ValueError("psf kernel must be finite, non-negative and not all zero")
    return k / k.sum()


def _psf_nodes(psf, u):
    """Shifts along each normal and their weights: (K, Q), (K, Q)."""
    K = u.shape[0]
    if psf is None:
        return np.zeros((K, 1)), np.ones((K, 1))
    if isinstance(psf, float):
        # a uniform rule out to 3.5 sigma, nodes at most sigma / 2 and 0.5 px apart: the
        # pixel-filtered profile has kinks, where Gauss-Hermite nodes do poorly
        z = np.linspace(-3.5 * psf, 3.5 * psf, max(15, int(math.ceil(7 * psf / 0.5)) + 1))
        w = np.exp(-0.5 * (z / psf) ** 2)
        return np.broadcast_to(z, (K, z.size)), np.broadcast_to(w / w.sum(), (K, z.size))
    iy, ix = np.nonzero(psf > 0)
    dy, dx = iy - psf.shape[0] // 2, ix - psf.shape[1] // 2
    # the image is blurred by the kernel: value(p) = sum_k psf[k] * sharp(p - offset_k); the
    # taps projected onto each normal, binned 0.25 px apart (the kernel's profile along u)
    proj = -(u[:, :1] * dx[None] + u[:, 1:] * dy[None])
    lo = np.floor(proj.min() / 0.25)
    pos = proj / 0.25 - lo
    b0 = np.floor(pos).astype(int)
    frac = pos - b0  # each tap split linearly between its two bins: the mean is kept
    nb = int(b0.max()) + 2
    wsum = np.zeros((K, nb))
    rows = np.repeat(np.arange(K), b0.shape[1])
    tw = np.broadcast_to(psf[iy, ix], proj.shape)
    np.add.at(wsum, (rows, b0.ravel()), (tw * (1 - frac)).ravel())
    np.add.at(wsum, (rows, b0.ravel() + 1), (tw * frac).ravel())
    keep = wsum.max(0) > 1e-3 * wsum.max()  # the far tails weigh nothing
    centres = (np.arange(nb) + lo) * 0.25
    w = wsum[:, keep]
    return np.broadcast_to(centres[keep], w.shape), w / w.sum(1, keepdims=True)


def _as_curves(mask_or_curves, shape):
    """Coarse curves [(points (N, 2) x, y, closed, occluding (N,) bool)] and the coarse mask."""
    from skimage.measure import find_contours

    if isinstance(mask_or_curves, (list, tuple)) or (
            isinstance(mask_or_curves, np.ndarray) and mask_or_curves.ndim == 2
            and mask_or_curves.shape[1] == 2 and mask_or_curves.shape != tuple(shape)):
        curves = [mask_or_curves] if isinstance(mask_or_curves, np.ndarray) else mask_or_curves
        out = []
        for i, c in enumerate(curves):
            c = np.asarray(c, dtype=np.float64)
            if c.ndim != 2 or c.shape[1] != 2 or len(c) < 3 or not np.all(np.isfinite(c)):
                raise ValueError(f"mask: contour {i} must be a finite (N, 2) array of (x, y) "
                                 f"with N >= 3, got shape {c.shape}")
            seg = np.median(np.hypot(*np.diff(c, axis=0).T))
            closed = bool(np.hypot(*(c[0] - c[-1])) <= max(1.5, 2 * seg))
            if closed and np.allclose(c[0], c[-1]):
                c = c[:-1]
            out.append((c, closed, np.ones(len(c), bool)))
        return out, None
    m = as_mask(mask_or_curves, shape, what="refine")
    if m.all():
        raise ValueError("mask covers the whole image: there is no contour to refine")
    h, w = shape
    out = []
    for c in find_contours(np.pad(m.astype(np.float64), 1), 0.5):
        if len(c) < 4:
            continue
        xy = c[:, ::-1] - 1.0
        if np.allclose(xy[0], xy[-1]):
            xy = xy[:-1]
        # segments along the padding are the image border, not an occluding contour
        occ = ~((xy[:, 0] <= -0.5 + 1e-9) | (xy[:, 0] >= w - 0.5 - 1e-9)
                | (xy[:, 1] <= -0.5 + 1e-9) | (xy[:, 1] >= h - 0.5 - 1e-9))
        out.append((xy, True, occ))
    return out, m


def _resample(xy, closed, occ, spacing):
    """Points ``spacing`` px apart along the polyline (arc length), with the nearest flag."""
    pts = np.vstack([xy, xy[:1]]) if closed else xy
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    n = max(int(round(total / spacing)), 3)
    q = np.linspace(0.0, total, n, endpoint=not closed)
    out = np.stack([np.interp(q, s, pts[:, 0]), np.interp(q, s, pts[:, 1])], -1)
    occ2 = np.concatenate([occ, occ[:1]]) if closed else occ
    near = np.clip(np.searchsorted(s, q), 0, len(occ2) - 1)
    near_prev = np.clip(near - 1, 0, len(occ2) - 1)
    return out, occ2[near] & occ2[near_prev]


def _frame(pts, closed, smooth):
    """Smoothed points, unit tangents, left normals and signed curvature (per px)."""
    mode = "wrap" if closed else "nearest"
    sm = gaussian_filter1d(pts, smooth, axis=0, mode=mode) if smooth > 0 else pts
    d1 = gaussian_filter1d(pts, max(smooth, 1.0), axis=0, order=1, mode=mode)
    d2 = gaussian_filter1d(pts, max(smooth, 1.0), axis=0, order=2, mode=mode)
    speed = np.maximum(np.hypot(d1[:, 0], d1[:, 1]), 1e-12)
    t = d1 / speed[:, None]
    nrm = np.stack([t[:, 1], -t[:, 0]], -1)
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed ** 3
    return sm, t, nrm, kappa


def _sample(img, xy):
    return map_coordinates(img, [xy[..., 1], xy[..., 0]], order=1, mode="nearest")


def _outward_sign(pts, nrm, mask, img, closed):
    """+1 if ``nrm`` points out of the object, from the mask (or the polygon, or brightness)."""
    if mask is not None:
        a = _sample(mask.astype(np.float64), pts + 2.0 * nrm)
        b = _sample(mask.astype(np.float64), pts - 2.0 * nrm)
        return 1.0 if np.mean(a - b) <= 0 else -1.0
    if closed:
        area = 0.5 * np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1)
                            * pts[:, 1])
        # (x, y) with y down: a positive shoelace area runs clockwise on screen; the left
        # normal (t_y, -t_x) then points outward
        return 1.0 if area > 0 else -1.0
    a = _sample(img, pts + 3.0 * nrm)
    b = _sample(img, pts - 3.0 * nrm)
    return 1.0 if np.mean(a - b) <= 0 else -1.0


# ----------------------------------------------------------------------------- model
class _Tables:
    """f, F1 = int_0^x f, F2 = int_0^x F1 of the profile over (direction of u, x = d / R)."""

    def __init__(self, model, light, view, irradiance):
        self.t = np.linspace(0.0, 1.0, _NT)
        self.x = self.t ** 2
        self.phi = np.linspace(0.0, 2 * np.pi, _NPHI)
        # camera frame: the image direction (u_x, u_y) is w = (u_x, -u_y, 0) on the sensor;
        # the surface normal on the contour is perpendicular to the view and projects onto w:
        # w - (w . v / v_z) z, normalised (w itself when v = z)
        v = view
        w = np.stack([np.cos(self.phi), -np.sin(self.phi), np.zeros_like(self.phi)], -1)
        ucam = w - (w @ v / v[2])[:, None] * np.array([0.0, 0.0, 1.0])
        ucam /= np.linalg.norm(ucam, axis=1, keepdims=True)
        sin_psi = 1.0 - self.x
        cos_psi = np.sqrt(np.clip(1.0 - sin_psi ** 2, 0.0, 1.0))
        n = sin_psi[None, :, None] * ucam[:, None, :] + cos_psi[None, :, None] * v
        f = np.asarray(model.radiance(n, light, v, irradiance), dtype=np.float64)
        # F1: cumulative trapezoid in t of the x-integrand (dx = 2 t dt), smooth at the
        # contour, where f ~ sqrt(x) or ~ x; F2: the exact integrals of the cubic Hermite
        # pieces of F1 (slopes f), so that F2's own Hermite pieces (slopes F1) are consistent
        dt = self.t[1] - self.t[0]
        g1 = f * 2 * self.t
        F1 = np.concatenate([np.zeros((_NPHI, 1)),
                             np.cumsum(0.5 * dt * (g1[:, 1:] + g1[:, :-1]), axis=1)], axis=1)
        h = np.diff(self.x)
        inc = h * (F1[:, 1:] + F1[:, :-1]) / 2 + h * h * (f[:, :-1] - f[:, 1:]) / 12
        F2 = np.concatenate([np.zeros((_NPHI, 1)), np.cumsum(inc, axis=1)], axis=1)
        self.f = f
        self.ends = np.stack([f[:, -1], F1[:, -1], F2[:, -1]], -1)  # (NPHI, 3) at x = 1
        # cubic Hermite of F2 (slopes F1) on each interval of x, as polynomial coefficients
        # in the local coordinate: (NPHI, NT - 1, 4); F1 is its derivative, so the model's
        # Jacobian is exact
        y0, y1, d0, d1 = F2[:, :-1], F2[:, 1:], F1[:, :-1] * h, F1[:, 1:] * h
        self.coef = np.stack([y0, d0, 3 * (y1 - y0) - 2 * d0 - d1, 2 * (y0 - y1) + d0 + d1], -1)

    def lerp(self, T, u):
        """Rows of a table ``T`` (NPHI, ...) at image normals ``u`` (K, 2), linear in the angle
        of ``u``: (K, ...)."""
        ang = np.mod(np.arctan2(u[:, 1], u[:, 0]), 2 * np.pi)
        pos = ang / (self.phi[1] - self.phi[0])
        j = np.clip(np.floor(pos).astype(int), 0, _NPHI - 2)
        w = (pos - j).reshape((-1,) + (1,) * (T.ndim - 1))
        return (1 - w) * T[j] + w * T[j + 1]

    def rows(self, u):
        """Per-profile tables for image normals ``u`` (K, 2)."""
        return _Rows(self.lerp(self.coef, u), self.lerp(self.ends, u), np.arange(len(u)))


@dataclass
class _Rows:
    coef: np.ndarray  # (K, NT - 1, 4) Hermite coefficients of F2 per interval
    ends: np.ndarray  # (K, 3) f, F1, F2 at x = 1
    idx: np.ndarray  # the profiles (rows of the tables) in use

    def __getitem__(self, sel):
        return _Rows(self.coef, self.ends, self.idx[sel])


def _hermite(x, T: _Rows, need_f1=True):  # F1 is None unless need_f1
    """F1(x), F2(x) per profile (x (K, ...) >= 0): F2 by cubic Hermite on the t = sqrt(x)
    nodes, F1 its derivative; beyond x = 1, where the local model's hemisphere ends, f is
    held constant."""
    K = T.idx.shape[0]
    shp = x.shape
    xf = x.reshape(K, -1)
    xc = np.minimum(xf, 1.0)
    jx = np.minimum(np.floor(np.sqrt(xc) * (_NT - 1)).astype(np.intp), _NT - 2)
    x0 = (jx / (_NT - 1)) ** 2
    hx = (jx + 1.0) ** 2 / (_NT - 1) ** 2 - x0
    s = (xc - x0) / hx
    c = T.coef.reshape(-1, 4)[jx + (T.idx * (_NT - 1))[:, None]]  # (K, M, 4)
    c0, c1, c2, c3 = c[..., 0], c[..., 1], c[..., 2], c[..., 3]
    G2 = ((c3 * s + c2) * s + c1) * s + c0
    G1 = ((3 * c3 * s + 2 * c2) * s + c1) / hx if need_f1 else None
    ex = xf - xc
    if np.any(ex > 0):
        fl, F1l, F2l = (e[:, None] for e in T.ends[T.idx].T)
        G2 = np.where(ex > 0, F2l + F1l * ex + 0.5 * fl * ex * ex, G2)
        if need_f1:
            G1 = np.where(ex > 0, F1l + fl * ex, G1)
    return (G1.reshape(shp) if need_f1 else None), G2.reshape(shp)


def _pixel_model(rows, s, theta, w1, w2, tau, wq, *, jac=True, basis=False):
    """Pixel values (K, P) of the profiles at pixel coordinates ``s`` along the normal, and
    the Jacobian (K, P, 4) in (s0, log R, a, b) (None when ``jac`` is False); ``basis``:
    only the responses to a unit ``a`` and a unit ``b``, (K, P) each.

    With ``sigma = s + tau - s0`` (``tau`` the PSF's shifts) the second antiderivative of the
    profile is ``a R^2 F2(-sigma / R)`` inside (sigma < 0) and ``b sigma^2 / 2`` outside; the
    pixel's trapezoid takes its second difference at the four corners ``+-h1, +-h2``."""
    s0, logR = theta[:, 0, None, None, None], theta[:, 1, None, None, None]
    a, b = theta[:, 2, None], theta[:, 3, None]
    R = np.exp(logR)
    h1 = (w1 + w2) / 2
    h2 = np.abs(w1 - w2) / 2
    corners = np.stack([h1, h2, -h2, -h1], -1)[:, None, None, :]  # (K, 1, 1, 4)
    # quadrature weights of the PSF times the second difference's signs, over the norm
    wts = (wq[:, :, None] * np.array([1.0, -1.0, -1.0, 1.0])) / (w1 * w2)[:, None, None]
    sig = s[:, :, None, None] + tau[:, None, :, None] - s0 + corners  # (K, P, Q, 4)
    x = np.maximum(-sig / R, 0.0)  # 0 outside, where F1 = F2 = 0
    F1, F2 = _hermite(x, rows, need_f1=jac and not basis)
    out = np.maximum(sig, 0.0)
    def fold(part):  # the PSF's quadrature and the second difference over the corners
        return np.einsum("kpqc,kqc->kp", part, wts)

    pa, pb = fold(R * R * F2), fold(0.5 * out * out)
    if basis:
        return pa, pb
    val = a * pa + b * pb
    if not jac:
        return val, None
    d_s0 = -(a * fold(-R * F1) + b * fold(out))
    d_lr = a * fold(R * (2 * F2 - x * F1)) * R[:, 0, 0]
    return val, np.stack([d_s0, d_lr, pa, pb], axis=-1)


# ----------------------------------------------------------------------------- profiles
def _gather(img, c, u, kappa, length, search, width):
    """Pixels of the strips: s (K, P) along the normal from c, values, valid."""
    h, w = img.shape
    K = len(c)
    tvec = np.stack([-u[:, 1], u[:, 0]], -1)
    half = width / 2
    ss = np.arange(-math.ceil(length) - 1, math.ceil(search) + 2, 0.5)
    tt = np.arange(-math.ceil(half) - 1, math.ceil(half) + 1.5, 0.5)
    grid = (c[:, None, None, :] + ss[None, :, None, None] * u[:, None, None, :]
            + tt[None, None, :, None] * tvec[:, None, None, :])
    pix = np.rint(grid).reshape(K, -1, 2).astype(np.int64)
    reach = int(math.ceil(length + search + width)) + 3
    lin = (pix[..., 1] + reach) * (w + 2 * reach) + pix[..., 0] + reach  # unique per pixel
    order = np.argsort(lin, axis=1, kind="stable")
    lin = np.take_along_axis(lin, order, axis=1)
    pix = np.take_along_axis(pix, order[..., None], axis=1)
    first = np.ones(lin.shape, bool)
    first[:, 1:] = lin[:, 1:] != lin[:, :-1]
    d = pix - c[:, None, :]
    s_lin = np.einsum("kpi,ki->kp", d, u)
    tau = np.einsum("kpi,ki->kp", d, tvec)
    inimg = (pix[..., 0] >= 0) & (pix[..., 0] < w) & (pix[..., 1] >= 0) & (pix[..., 1] < h)
    # distance to the contour, which bends away from its tangent by kappa tau^2 / 2
    s = s_lin + 0.5 * kappa[:, None] * tau * tau / np.maximum(1 + kappa[:, None] * s_lin, 0.1)
    valid = first & inimg & (np.abs(tau) <= half) & (s >= -length) & (s <= search)
    # compact the valid pixels to the front of each row
    nvalid = valid.sum(1)
    P = max(int(nvalid.max()), 1)
    idx = np.argsort(~valid, axis=1, kind="stable")[:, :P]
    s = np.take_along_axis(s, idx, 1)
    pix = np.take_along_axis(pix, idx[..., None], 1)
    valid = np.take_along_axis(valid, idx, 1)
    px = np.clip(pix[..., 0], 0, w - 1)
    py = np.clip(pix[..., 1], 0, h - 1)
    vals = np.where(valid, img[py, px], 0.0)
    return s, vals, valid


def _footprint(u):
    w1, w2 = np.abs(u[:, 0]), np.abs(u[:, 1])
    lo = np.minimum(w1, w2)
    hi = np.maximum(w1, w2)
    return hi, np.maximum(lo, _W2_MIN)


def _init_theta(s, vals, valid, rows, R0, w1, w2, tau, wq, length):
    """Offset at the outermost crossing of 5% of the contrast; R from a short grid; a, b by
    least squares."""
    K = s.shape[0]
    big = np.where(valid, vals, -np.inf)
    small = np.where(valid, vals, np.inf)
    hi = np.max(big, axis=1)
    lo = np.min(small, axis=1)
    lo = np.where(np.isfinite(lo), lo, 0.0)
    hi = np.where(np.isfinite(hi), hi, 0.0)
    outer = valid & (s > np.max(np.where(valid, s, -np.inf), 1, keepdims=True) - 2.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: no outer pixel
        bg = np.nanmedian(np.where(outer, vals, np.nan), axis=1)
    bg = np.where(np.isfinite(bg), bg, lo)
    level = bg + 0.05 * (hi - bg)
    above = valid & (vals > level[:, None])
    s_init = np.max(np.where(above, s, -np.inf), axis=1)
    s_init = np.where(np.isfinite(s_init), s_init + 0.5, 0.0)
    best = None
    # R from the contour's curvature (a sphere's), or 3 strip lengths (a cylinder's contour is
    # straight)
    # and the offset from a pixel either side: the crossing moves with R (a small grid of
    # variable projections, since the fit's valley in (offset, R) is long and curved)
    grid = [(ds, Ri) for ds in (0.0, -1.0, 1.0) for Ri in (R0, np.full(K, 3.0 * length))]
    for ds, Ri in grid:
        th = np.stack([s_init + ds, np.log(Ri), np.ones(K), np.zeros(K)], -1)
        A, B = _pixel_model(rows, s, th, w1, w2, tau, wq, basis=True)
        ab, cost = _lsq2(A, B, vals, valid)
        th[:, 2:] = ab
        if best is None:
            best, best_cost = th, cost
        else:
            better = cost < best_cost
            best[better] = th[better]
            best_cost = np.minimum(cost, best_cost)
    return best


def _lsq2(A, B, y, valid):
    """Per-profile least squares y ~ a A + b B (a >= 0); returns (K, 2) and the cost."""
    m = valid.astype(np.float64)
    aa = np.sum(m * A * A, 1)
    ab = np.sum(m * A * B, 1)
    bb = np.sum(m * B * B, 1)
    ay = np.sum(m * A * y, 1)
    by = np.sum(m * B * y, 1)
    det = aa * bb - ab * ab
    ok = det > 1e-12 * np.maximum(aa * bb, 1e-300)
    a = np.where(ok, (bb * ay - ab * by) / np.where(ok, det, 1), 0.0)
    b = np.where(ok, (aa * by - ab * ay) / np.where(ok, det, 1), by / np.maximum(bb, 1e-300))
    neg = a < 0
    a = np.where(neg, 0.0, a)
    b = np.where(neg, by / np.maximum(bb, 1e-300), b)
    r = (a[:, None] * A + b[:, None] * B - y) * m
    return np.stack([a, b], -1), np.sum(r * r, 1)


def _huber(r, scale, k=1.345):
    ar = np.abs(r)
    c = k * scale
    return np.where(ar <= c, 1.0, c / np.maximum(ar, 1e-300))


def _fit(s, vals, valid, rows, theta, w1, w2, tau, wq, *, length, search, max_iter, tol,
         noise_floor):
    """Batched Levenberg-Marquardt with Huber IRLS weights; only the profiles that have not
    converged are evaluated. Returns theta, the variances of its parameters, the iterations
    and the residual scale of each profile."""
    K = s.shape[0]
    theta = theta.copy()
    lam = np.full(K, 1e-3)
    m = valid.astype(np.float64)
    val, J = _pixel_model(rows, s, theta, w1, w2, tau, wq)
    r = (val - vals) * m
    scale = max(1.4826 * float(np.median(np.abs(r[valid]))) if valid.any() else 0.0,
                noise_floor)
    lo = np.array([-length, np.log(1.0), 0.0, -np.inf])
    hi = np.array([search, np.log(1e5), np.inf, np.inf])
    eye = np.eye(4)
    act = np.arange(K)
    it = 0
    converged = np.zeros(K, bool)
    for _ in range(max_iter):
        it += 1
        Ja, ra, ma = J[act], r[act], m[act]
        wts = _huber(ra, scale) * ma
        cost = np.sum(wts * ra * ra, 1)
        Jw = Ja * wts[..., None]
        H = np.einsum("kpi,kpj->kij", Jw, Ja)
        g = np.einsum("kpi,kp->ki", Jw, ra)
        d = np.einsum("kii->ki", H)
        A = H + (lam[act, None] * d + 1e-12 * d + 1e-300)[..., None] * eye
        with np.errstate(all="ignore"):
            step = -np.linalg.solve(A, g[..., None])[..., 0]
        step = np.where(np.isfinite(step), step, 0.0)
        step[:, 0] = np.clip(step[:, 0], -2.0, 2.0)
        step[:, 1] = np.clip(step[:, 1], -0.7, 0.7)  # at most 2x in R per step
        theta_prev = theta[act]
        trial = np.clip(theta_prev + step, lo, hi)
        tval, tJ = _pixel_model(rows[act], s[act], trial, w1[act], w2[act], tau[act], wq[act])
        tr = (tval - vals[act]) * ma
        ok = np.sum(wts * tr * tr, 1) <= cost
        acc = act[ok]
        theta[acc], J[acc], r[acc] = trial[ok], tJ[ok], tr[ok]
        lam[act] = np.where(ok, np.maximum(lam[act] / 3, 1e-9), lam[act] * 4)
        moved = trial - theta_prev
        done = (ok & (np.abs(moved[:, 0]) < tol) & (np.abs(moved[:, 1]) < 1e-2)) \
            | (lam[act] >= 1e8)
        converged[act[done & (lam[act] < 1e8)]] = True
        act = act[~done]
        if act.size == 0:
            break
    wts = _huber(r, scale) * m
    Jw = J * wts[..., None]
    H = np.einsum("kpi,kpj->kij", Jw, J)
    nvalid = np.maximum(valid.sum(1) - 4, 1)
    s2 = np.maximum(np.sum(wts * r * r, 1) / nvalid, noise_floor ** 2)
    cov = np.full((K, 4), np.inf)
    with np.errstate(all="ignore"):
        dn = 1.0 / np.sqrt(np.maximum(np.einsum("kii->ki", H), 1e-300))
        good = np.linalg.cond(H * dn[:, :, None] * dn[:, None, :]) < 1e14  # scale-free
    if good.any():
        cov[good] = np.einsum("kii->ki", np.linalg.inv(H[good])) * s2[good, None]
    return theta, cov, it, np.sqrt(s2), converged


# ----------------------------------------------------------------------------- front door
def refine_occluding_contour(image: Any, mask: Any = None, *, model: Any = "lambert",
                             light: Any = None, view: Any = (0.0, 0.0, 1.0),
                             irradiance: float = 1.0, psf: Any = None, length: float = 16.0,
                             search: float = 10.0, width: float = 2.0, spacing: float = 1.0,
                             smooth: float = 4.0, passes: int = 2, min_contrast: float = 0.1,
                             max_sigma: float = 0.25, max_iter: int = 40,
                             tol: float = 1e-3) -> ContourResult:
    """Refine a coarse occluding contour to sub-pixel accuracy with the reflectance model.

    Parameters
    ----------
    image : array_like (H, W) or (H, W, 3)
        Radiance (float), or an 8/16-bit image (scaled to [0, 1]); colour is averaged.
    mask : array_like (H, W) bool, (N, 2) polyline, list of polylines, or None
        The coarse silhouette (a threshold, a segmentation), or contour polylines in image
        (x, y) (closed when their ends meet; an open one's outside is its darker side).
        None: a low threshold between the populations of Otsu's split (10% of the way from
        the background's median to the object's 99th percentile).
    model : str or reflectance model
        Any model of :mod:`reflectance` (Lambert, Wolff, Oren-Nayar, ...).
    light : array_like (3,)
        Direction toward the light in the camera frame (x right, y up, z toward the viewer).
    view : array_like (3,)
        Direction toward the viewer (orthographic), default (0, 0, 1).
    irradiance : float
        Of the light (the fitted albedo scale absorbs it).
    psf : None, float or 2-D array
        The optical blur beyond the pixel's area: a Gaussian sigma in px, or a kernel (odd
        sides, centred, normalised here).
    length, search : float
        The strip of a profile reaches ``length`` px inside and ``search`` px outside the
        current contour (the coarse contour may be up to about ``search - 2`` px off).
    width : float
        Width of the strip across the normal, px.
    spacing : float
        Distance between contour samples along the coarse contour, px.
    smooth : float
        Gaussian smoothing of the coarse contour along its arc length, px (its normals).
    passes : int
        Fit passes; each after the first re-centres the strips on the refined contour.
    min_contrast : float
        A point is trusted only if its fitted profile's contrast reaches this fraction of the
        image's bright level (the 99th percentile inside the mask).
    max_sigma : float
        ... and if the standard error of its offset is at most this, px.
    max_iter, tol : int, float
        Levenberg-Marquardt iterations per pass, and the offset step (px) at convergence.

    Returns
    -------
    ContourResult

    Raises
    ------
    ValueError
        No light or a zero light, NaN in the image, mask and image shapes that differ, an empty
        or full mask, malformed polylines or PSF, parameters out of range.

    Examples
    --------
    >>> from datasets_synth import render, sphere
    >>> b = render(sphere((96, 96), 36), "wolff", [0, 0, 1])
    >>> r = refine_occluding_contour(b.images[0], b.mask, model="wolff", light=[0, 0, 1])
    >>> bool(r.success), r.points.shape[1]
    (True, 2)
    """
    t0 = time.perf_counter()
    if light is None:
        raise ValueError("light is required: the direction toward the light, shape (3,)")
    lgt = np.asarray(unit_directions(light, "light", pattern="3"), dtype=np.float64)
    v = np.asarray(unit_directions(view, "view", pattern="3"), dtype=np.float64)
    if v[2] <= 0.5:
        raise ValueError(f"view must face the camera (view . z > 0.5), got {v.tolist()}")
    img = _grey(image)
    mdl = get_model(model)
    irr = float(irradiance)
    if not (math.isfinite(irr) and irr > 0):
        raise ValueError(f"irradiance must be finite and > 0, got {irradiance!r}")
    for name, val, low in (("length", length, 2.0), ("search", search, 1.0),
                           ("width", width, 0.5), ("spacing", spacing, 0.1),
                           ("max_sigma", max_sigma, 1e-6)):
        if not (isinstance(val, (int, float, np.integer, np.floating)) and math.isfinite(val)
                and val >= low):
            raise ValueError(f"{name} must be a number >= {low}, got {val!r}")
    if not (math.isfinite(smooth) and smooth >= 0):
        raise ValueError(f"smooth must be >= 0 (px), got {smooth!r}")
    if not (0 <= min_contrast < 1):
        raise ValueError(f"min_contrast must be in [0, 1), got {min_contrast!r}")
    for name, val in (("passes", passes), ("max_iter", max_iter)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
            raise ValueError(f"{name} must be a positive integer, got {val!r}")
    psf = _check_psf(psf)
    if mask is None:
        from skimage.filters import threshold_otsu

        if np.ptp(img) == 0:
            raise ValueError("image is constant: no threshold gives a mask (pass mask=)")
        # Otsu's split finds the two populations; the mask is a low threshold between them
        # (10% of the way up), which lies within a few pixels of the contour
        t = threshold_otsu(img)
        lo, hi = np.median(img[img <= t]), np.percentile(img[img > t], 99)
        mask = img > lo + 0.1 * (hi - lo)
    curves, cmask = _as_curves(mask, img.shape)

    # contour samples of every curve
    samples = []
    for ci, (xy, closed, occ) in enumerate(curves):
        pts, occ_r = _resample(xy, closed, occ, spacing)
        occ0 = occ_r
        if not occ_r.all():
            # the smoothed normals bend round the corners with the image border: drop the
            # samples within reach of the smoothing
            k = int(math.ceil(2 * smooth / spacing)) + 1
            occ_r = ~maximum_filter1d(~occ_r, 2 * k + 1, mode="wrap" if closed else "nearest")
        sm, _, nrm, kappa = _frame(pts, closed, smooth / spacing)
        sign = _outward_sign(sm, nrm, cmask, img, closed)
        samples.append(dict(curve=ci, closed=closed, pts=sm, u=sign * nrm, kappa=sign * kappa,
                            occ=occ_r, occ0=occ0, coarse=sm.copy(), raw=pts))
    allc = np.concatenate([d["pts"][d["occ"]] for d in samples]) if samples else np.zeros((0, 2))
    if len(allc) == 0:
        raise ValueError("mask has no occluding contour inside the image (only image borders)")
    ref_mask = cmask if cmask is not None else np.ones(img.shape, bool)
    bright = float(np.percentile(img[ref_mask], 99)) if ref_mask.any() else float(img.max())
    bright = max(bright, 1e-12)

    tables = _Tables(mdl, lgt, v, irr)
    c = allc
    u = np.concatenate([d["u"][d["occ"]] for d in samples])
    kap = np.concatenate([d["kappa"][d["occ"]] for d in samples])
    cid = np.concatenate([np.full(int(d["occ"].sum()), d["curve"]) for d in samples])
    coarse = c.copy()
    theta = None
    its = 0
    history = []
    noise_floor = 1e-9 * bright
    sel = np.arange(len(c))  # the profiles (re)fitted in this pass
    cov = np.zeros((len(c), 4))
    rms = np.full(len(c), np.inf)  # residual scale of each profile's fit
    conv = np.zeros(len(c), bool)
    for p in range(passes):
        c_start = c.copy()
        if sel.size:
            uu = u[sel]
            rows = tables.rows(uu)
            w1, w2 = _footprint(uu)
            tau, wq = _psf_nodes(psf, uu)
            s, vals, valid = _gather(img, c[sel], uu, kap[sel], length, search, width)
            if p == 0:
                R0 = np.clip(1.0 / np.maximum(np.abs(kap), 1e-6), 2 * length, 500.0)
                theta = _init_theta(s, vals, valid, rows, R0, w1, w2, tau, wq, length)
                # strips without the contrast to be trusted are not fitted
                span = np.max(np.where(valid, vals, -np.inf), 1) \
                    - np.min(np.where(valid, vals, np.inf), 1)
                lit = span >= 0.5 * min_contrast * bright
                lit_all = lit
                cov[~lit] = np.inf
                sel = sel[lit]
                rows, w1, w2, tau, wq = rows[lit], w1[lit], w2[lit], tau[lit], wq[lit]
                s, vals, valid, uu = s[lit], vals[lit], valid[lit], uu[lit]
                if not sel.size:
                    break
            th = theta[sel]
            if p:  # the strips were re-centred on the refined points
                th[:, 0] = 0.0
            th, cv, it, rms_s, conv_s = _fit(s, vals, valid, rows, th, w1, w2, tau, wq,
                                             length=length, search=search, max_iter=max_iter,
                                             tol=tol, noise_floor=noise_floor)
            theta[sel], cov[sel], rms[sel], conv[sel] = th, cv, rms_s, conv_s
            c[sel] = c[sel] + th[:, :1] * uu
            its += it
            history.append(dict(passes=p + 1, profiles=int(sel.size), iterations=it,
                                median_offset=float(np.median(np.abs(th[:, 0])))))
        if p + 1 < passes:
            # re-centre the strips that moved (or turned) on the smoothed refined curves,
            # with their normals; the others keep their fit
            # strips whose fit is not to be trusted (at a bound, uncertain, not converged)
            # would bend their neighbours' normals: they follow the good ones around them
            good = (lit_all & conv & (np.sqrt(cov[:, 0]) <= max_sigma)
                    & (theta[:, 0] > -length + 1) & (theta[:, 0] < search - 1))
            cf = _follow_good(c, c_start, u, good, cid, samples)
            c2, u2, kap2 = _reframe(cf, cid, samples, smooth / spacing)
            turned = np.einsum("ki,ki->k", u, u2) < math.cos(math.radians(1.0))
            moved = np.zeros(len(c), bool)
            moved[sel] = np.abs(theta[sel, 0]) > search / 2
            sel = np.nonzero((moved | turned) & lit_all)[0]
            c[sel] = c2[sel]
            u, kap = u2, kap2
    # trust
    R = np.exp(theta[:, 1])
    a, b = theta[:, 2], theta[:, 3]
    xmax = np.minimum(length / R, 1.0)
    j = np.clip(np.round(np.sqrt(xmax) * (_NT - 1)).astype(int), 1, _NT - 1)
    fmax = np.max(np.where(np.arange(_NT) <= j[:, None], tables.lerp(tables.f, u), -np.inf),
                  axis=1)
    contrast = np.abs(a * fmax - b)
    sig = np.sqrt(cov[:, 0])
    fitted = np.isfinite(rms)
    rms_cap = max(4 * float(np.median(rms[fitted])), 0.002 * bright) if fitted.any() else 0.0
    trusted = ((contrast >= min_contrast * bright) & (sig <= max_sigma) & (a > 0) & conv
               & (rms <= rms_cap)
               & (theta[:, 0] > -length + 1) & (theta[:, 0] < search - 1)
               & np.isfinite(sig))
    offset = np.einsum("ki,ki->k", c - coarse, u)
    refined_mask = _refined_mask(cmask, samples, c, cid, trusted, offset, img.shape) \
        if all(d["closed"] for d in samples) else None
    n = int(trusted.sum())
    msg = (f"{n} of {len(trusted)} contour points trusted "
           f"({len(trusted) - n} too dark, too uncertain or out of range)")
    return ContourResult(points=c[trusted], normals=u[trusted], radius=R[trusted],
                         confidence=1.0 / (1.0 + (sig[trusted] / 0.1) ** 2),
                         sigma=sig[trusted], albedo=a[trusted], background=b[trusted],
                         offset=offset[trusted], curve=cid[trusted], mask=refined_mask,
                         profiles=len(trusted), success=n > 0,
                         message=msg if n else "no contour point is lit enough to be trusted; "
                         + msg, iterations=its, time=time.perf_counter() - t0, history=history)


def _runs(occ, closed):
    """Index arrays of the runs of consecutive occluding samples (one run may wrap)."""
    n = len(occ)
    if occ.all():
        return [np.arange(n)]
    idx = np.nonzero(occ)[0]
    if idx.size == 0:
        return []
    runs = np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1)
    if closed and len(runs) > 1 and runs[0][0] == 0 and runs[-1][-1] == n - 1:
        runs = [np.concatenate([runs[-1], runs[0]])] + runs[1:-1]
    return runs


def _follow_good(c, c_start, u, good, cid, samples):
    """``c`` with the offsets of the rows not ``good`` interpolated, along each curve, from
    the good rows around them (periodic on closed curves; unchanged where none is good)."""
    off = np.einsum("ki,ki->k", c - c_start, u)
    out = c.copy()
    for d in samples:
        rows = np.nonzero(cid == d["curve"])[0]
        g = good[rows]
        if not g.any() or g.all():
            continue
        idx = np.nonzero(d["occ"])[0]  # the rows' sample positions along the curve
        f = np.interp(idx, idx[g], off[rows][g], period=len(d["occ"]) if d["closed"] else None)
        bad = rows[~g]
        out[bad] = c_start[bad] + f[~g, None] * u[bad]
    return out


def _reframe(pts, cid, samples, smooth):
    """Strip centres, normals and curvature of the refined points, run by run (same order).
    Each curve's samples are stored in ``samples`` order; the normals keep their side."""
    out_c, out_u, out_k = np.empty_like(pts), np.empty_like(pts), np.empty(len(pts))
    for d in samples:
        pos = np.nonzero(cid == d["curve"])[0]  # rows of this curve, in sample order
        if pos.size == 0:
            continue
        local = np.full(len(d["occ"]), -1)
        local[np.nonzero(d["occ"])[0]] = pos
        for run in _runs(d["occ"], d["closed"]):
            rows = local[run]
            whole = d["closed"] and len(run) == len(d["occ"])
            sm, _, nrm, kappa = _frame(pts[rows], whole, smooth)
            sign = np.where(np.einsum("ki,ki->k", nrm, d["u"][run]) >= 0, 1.0, -1.0)
            out_c[rows] = sm
            out_u[rows] = nrm * sign[:, None]
            out_k[rows] = kappa * sign
            d["u"] = d["u"].copy()
            d["u"][run] = out_u[rows]
    return out_c, out_u, out_k


def _refined_mask(cmask, samples, c, cid, trusted, offset, shape):
    """Pixel centres inside the refined closed curves (even-odd), near the trusted points;
    elsewhere the coarse mask (or the coarse polygons)."""
    from scipy.spatial import cKDTree
    from skimage.measure import points_in_poly

    h, w = shape
    polys, moved = [], []
    for d in samples:
        # the image border where the curve runs along it, else the smoothed coarse contour
        pts = np.where(d["occ0"][:, None], d["coarse"], d["raw"])
        sel = cid == d["curve"]
        occ_idx = np.nonzero(d["occ"])[0]
        if sel.any():
            off = offset[sel]
            tr = trusted[sel]
            if tr.any():
                # the other samples off the image border take the offset of the trusted ones
                # around them (by arc length; periodic on closed curves)
                near = np.nonzero(d["occ0"])[0]
                per = len(d["occ"]) if d["closed"] else None
                known = occ_idx[tr]
                off = np.interp(near, known, off[tr], period=per)
                # samples dropped next to the border: from their unsmoothed position, along
                # the normal of the trusted samples around them
                un = np.stack([np.interp(near, known, d["u"][known, i], period=per)
                               for i in (0, 1)], -1)
                un /= np.maximum(np.linalg.norm(un, axis=1, keepdims=True), 1e-12)
                fit = d["occ"][near]
                base = np.where(fit[:, None], d["coarse"][near], d["raw"][near])
                dirs = np.where(fit[:, None], d["u"][near], un)
                pts[near] = base + off[:, None] * dirs
                moved.append(pts[near])
        polys.append(pts)
    if cmask is None:
        yy, xx = np.mgrid[:h, :w]
        grid = np.stack([xx.ravel(), yy.ravel()], -1).astype(np.float64)
        inside = np.zeros(h * w, bool)
        for pts in polys:
            inside ^= points_in_poly(grid, pts)
        return inside.reshape(h, w)
    out = cmask.copy()
    if not moved:
        return out
    tp = np.concatenate(moved)  # the refined stretches of the contour
    tree = cKDTree(tp)
    reach = float(np.max(np.abs(offset))) + 3.0
    lo = np.floor(tp.min(0) - reach).astype(int)
    hi = np.ceil(tp.max(0) + reach).astype(int)
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(hi[0], w - 1), min(hi[1], h - 1)
    yy, xx = np.mgrid[y0:y1 + 1, x0:x1 + 1]
    grid = np.stack([xx.ravel(), yy.ravel()], -1).astype(np.float64)
    dist, _ = tree.query(grid, distance_upper_bound=reach)
    band = np.isfinite(dist)
    inside = np.zeros(band.sum(), bool)
    for pts in polys:
        inside ^= points_in_poly(grid[band], pts)
    sub = out[y0:y1 + 1, x0:x1 + 1].ravel()
    sub[band] = inside
    out[y0:y1 + 1, x0:x1 + 1] = sub.reshape(yy.shape)
    return out
