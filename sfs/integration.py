r"""Normal integration: depth from a normal map, orthographic or perspective.

``integrate(normals, mask, *, method, K, prior)``. The normals give, per pixel, the derivatives
of the unknown along the columns (``u``) and the rows (``v``) of the image:

* orthographic: the height ``z`` toward the viewer (:mod:`reflectance.conventions`, y up):
  ``dz/du = -n_x / n_z``, ``dz/dv = +n_y / n_z``; ``depth`` is defined up to an additive
  constant (each connected part of the mask has mean 0).
* perspective (``K``, OpenCV intrinsics): the log of the depth along the optical axis
  (Quéau, Durou & Aujol, "Normal integration: a survey", JMIV 2018, section 2.2):
  ``d log z / du = -(n . K^-1 e_u) / (n . K^-1 [u, v, 1])`` with ``n`` in OpenCV's frame, likewise
  for ``v``; ``depth = exp(log z)`` is positive and defined up to a global scale (each part has
  geometric mean 1).

Methods (``INTEGRATION_METHODS``):

* ``"fft"``: Frankot & Chellappa (1988), periodic, on the full rectangle.
* ``"dct"``: Simchony, Chellappa & Shao (1990), the least-squares (Neumann) solution on the full
  rectangle by one DCT-II pair.
* ``"poisson"``: least squares on an arbitrary mask: one equation per pair of neighbouring
  pixels inside the mask (the mean of their two gradients against their depth difference),
  solved by conjugate gradients preconditioned with algebraic multigrid (pyamg).
* ``"bilateral"``: discontinuity-preserving integration (Cao et al., "Bilateral normal
  integration", ECCV 2022): one-sided differences in the four directions, weighted by
  ``sigmoid(k ((D^- z)^2 - (D^+ z)^2))`` and re-estimated by iteratively reweighted least squares;
  optional fusion of a depth prior.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ._checks import as_mask, check_K

log = logging.getLogger(__name__)

__all__ = ["integrate", "IntegrationResult", "INTEGRATION_METHODS", "normals_to_log_gradients"]

INTEGRATION_METHODS = ("fft", "dct", "poisson", "bilateral")
_REBUILD = 8  # rebuild the multigrid hierarchy every 8 reweighting rounds
_CG_TOL_BILATERAL = 1e-3  # per-round CG tolerance (the authors use 1e-3 too)


@dataclass
class IntegrationResult:
    """What :func:`integrate` returns.

    Attributes
    ----------
    depth : (H, W)
        Orthographic: height toward the viewer, up to an additive constant per connected part
        of the mask. Perspective: positive depth along the optical axis, up to a global scale
        per part. NaN outside the mask.
    success : bool
    message : str
    iterations : int
        Solver iterations (CG iterations; for "bilateral" the reweighting rounds).
    residual : float
        RMS over the equations of the weighted residual ``c (D z - g)`` (``"poisson"``,
        ``"bilateral"``; NaN for ``"fft"`` and ``"dct"``, which do not form the equations).
    components : int
        Connected parts of the mask, integrated separately.
    method : str
    perspective : bool
    history : list of float
        Energy per reweighting round ("bilateral").
    time : float
        Seconds.
    """

    depth: np.ndarray
    success: bool
    message: str
    iterations: int
    residual: float
    components: int
    method: str
    perspective: bool
    history: list = field(default_factory=list)
    time: float = 0.0


# --------------------------------------------------------------------------- gradients
def _check_inputs(normals, mask, K):
    n = np.asarray(normals, dtype=np.float64)
    if n.ndim != 3 or n.shape[-1] != 3 or n.shape[0] < 2 or n.shape[1] < 2:
        raise ValueError(f"normals must have shape (H, W, 3) with H, W >= 2, got {n.shape}")
    h, w = n.shape[:2]
    m = as_mask(mask, (h, w), what="integrate")
    with np.errstate(over="ignore", invalid="ignore"):
        finite = np.isfinite(np.add.reduce(n if m.all() else n[m], axis=None))
    if not finite:
        raise ValueError("normals must be finite inside the mask (found NaN or infinity)")
    return n, m, check_K(K)


def normals_to_log_gradients(normals: np.ndarray, mask: np.ndarray, K: np.ndarray | None):
    """Per-pixel derivatives ``(g_u, g_v)`` of the unknown along columns and rows, and the
    denominator ``c`` they were divided by (``n_z``, or ``|n . ray|`` in perspective).

    Orthographic (``K`` None): of the height; perspective: of the log depth (module docstring).
    The solvers weight each equation by ``c^2``: they minimise ``c (D z - g) = c D z + n_x``
    (the form that does not divide by a vanishing ``n_z``; Quéau et al. 2018, Cao et al. 2022),
    so unreliable gradients near occluding contours count little.
    Raises ValueError where the normals are parallel to the image plane / viewing rays.
    """
    n = normals
    if K is None:
        nz = n[..., 2]
        full = bool(mask.all())
        bad = nz <= 1e-12
        if not full:
            bad &= mask
        if bad.any():
            raise ValueError(f"normals must have n_z > 0 inside the mask (orthographic); "
                             f"{int(bad.sum())} pixels do not")
        if full:
            inv = -1.0 / nz
            return n[..., 0] * inv, n[..., 1] * -inv, nz
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(mask, -1.0 / nz, 0.0)
        return n[..., 0] * inv, n[..., 1] * -inv, np.where(mask, nz, 0.0)
    h, w = mask.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    Kinv = np.linalg.inv(K)
    ncv = n * np.array([1.0, -1.0, -1.0])  # our frame -> OpenCV (x right, y down, z forward)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ Kinv.T
    den = (ncv * rays).sum(-1)
    bad = mask & (np.abs(den) <= 1e-12)
    if bad.any():
        raise ValueError(f"normals must not be perpendicular to the viewing ray; "
                         f"{int(bad.sum())} pixels are")
    with np.errstate(divide="ignore", invalid="ignore"):
        gu = np.where(mask, -(ncv @ Kinv[:, 0]) / den, 0.0)
        gv = np.where(mask, -(ncv @ Kinv[:, 1]) / den, 0.0)
    # c = f |n . ray|: the scale of the authors' perspective equations, which makes the
    # bilateral weights' argument O(1) (log-depth differences are O(1/f) per pixel).
    return gu, gv, np.where(mask, np.sqrt(K[0, 0] * K[1, 1]) * np.abs(den), 0.0)


# --------------------------------------------------------------------------- full-rectangle
def _fft(gu, gv):
    h, w = gu.shape
    wu = 2 * np.pi * np.fft.fftfreq(w)[None, :]
    wv = 2 * np.pi * np.fft.fftfreq(h)[:, None]
    Gu, Gv = np.fft.fft2(gu), np.fft.fft2(gv)
    den = wu * wu + wv * wv
    den[0, 0] = 1.0
    Z = (-1j * wu * Gu - 1j * wv * Gv) / den
    Z[0, 0] = 0.0
    return np.real(np.fft.ifft2(Z))


def _dct(gu, gv):
    """Least squares on the full grid with forward differences and averaged gradients, whose
    normal equations are the Neumann Laplacian, diagonal in the DCT-II basis."""
    from scipy.fft import dctn, idctn

    h, w = gu.shape
    # D^T b with b the averaged gradients on the equations z[:, j+1] - z[:, j] = bu (and v)
    bu = gu[:, 1:] + gu[:, :-1]
    bu *= 0.5
    bv = gv[1:, :] + gv[:-1, :]
    bv *= 0.5
    rhs = np.zeros((h, w))
    rhs[:, 1:] = bu
    rhs[:, :-1] -= bu
    rhs[1:, :] += bv
    rhs[:-1, :] -= bv
    lam = (2 - 2 * np.cos(np.pi * np.arange(w) / w))[None, :] + \
        (2 - 2 * np.cos(np.pi * np.arange(h) / h))[:, None]
    lam[0, 0] = 1.0
    c = dctn(rhs, type=2, norm="ortho", overwrite_x=True)
    c /= lam
    c[0, 0] = 0.0
    return idctn(c, type=2, norm="ortho", overwrite_x=True)


# --------------------------------------------------------------------------- masked, sparse
@dataclass
class _Grid:
    """Pixels of the mask and their neighbour pairs, as sparse difference operators."""

    mask: np.ndarray
    index: np.ndarray  # (H, W) -> unknown number, -1 outside
    n: int
    # For each direction: (pixel, neighbour) unknown numbers of the pairs inside the mask.
    pairs: dict


def _grid(mask: np.ndarray) -> _Grid:
    idx = np.full(mask.shape, -1, dtype=np.int64)
    idx[mask] = np.arange(int(mask.sum()))
    pairs = {}
    # +u: right neighbour, -u: left, +v: down, -v: up
    for key, (di, dj) in {"u+": (0, 1), "u-": (0, -1), "v+": (1, 0), "v-": (-1, 0)}.items():
        src = idx
        h, w = mask.shape
        i0, i1 = max(0, -di), h - max(0, di)
        j0, j1 = max(0, -dj), w - max(0, dj)
        a = src[i0:i1, j0:j1]
        b = src[i0 + di:i1 + di, j0 + dj:j1 + dj]
        ok = (a >= 0) & (b >= 0)
        pairs[key] = (a[ok], b[ok], (np.nonzero(ok)[0] + i0, np.nonzero(ok)[1] + j0))
    return _Grid(mask, idx, int(mask.sum()), pairs)


def _difference(n: int, a: np.ndarray, b: np.ndarray) -> sp.csr_matrix:
    """Rows z[b] - z[a]."""
    e = a.size
    rows = np.repeat(np.arange(e), 2)
    cols = np.stack([b, a], 1).ravel()
    vals = np.tile([1.0, -1.0], e)
    return sp.csr_matrix((vals, (rows, cols)), shape=(e, n))


def _components(grid: _Grid):
    a, b, _ = grid.pairs["u+"]
    c, d, _ = grid.pairs["v+"]
    adj = sp.coo_matrix((np.ones(a.size + c.size), (np.r_[a, c], np.r_[b, d])),
                        shape=(grid.n, grid.n))
    return connected_components(adj, directed=False)


def _solve_spd(A: sp.csr_matrix, b: np.ndarray, x0, *, tol: float, pinned: np.ndarray,
               ml=None):
    """Solve A x = b with the unknowns ``pinned`` held at 0 (one per component: the system
    is then positive definite), by AMG-preconditioned CG. Returns (x, iterations, ml)."""
    import pyamg
    from scipy.sparse.linalg import cg

    keep = np.ones(A.shape[0], bool)
    keep[pinned] = False
    Ar = A[keep][:, keep].tocsr()
    br = b[keep]
    if ml is None:
        # 'local' weighting bounds the prolongation smoother's spectral radius by Gershgorin
        # instead of a randomised estimate: cheaper, and the result is deterministic.
        # One forward Gauss-Seidel sweep before and one backward after: a symmetric
        # preconditioner at half the cost of the default symmetric sweeps (measured 26% faster).
        ml = pyamg.smoothed_aggregation_solver(
            Ar, symmetry="symmetric", max_coarse=500, smooth=("jacobi", {"weighting": "local"}),
            presmoother=("gauss_seidel", {"sweep": "forward"}),
            postsmoother=("gauss_seidel", {"sweep": "backward"}))
    its = [0]

    def count(_):
        its[0] += 1

    x0r = None if x0 is None else x0[keep]
    xr, info = cg(Ar, br, x0=x0r, rtol=tol, atol=0.0, maxiter=2000,
                  M=ml.aspreconditioner(cycle="V"), callback=count)
    x = np.zeros(A.shape[0])
    x[keep] = xr
    return x, its[0], ml, info


def _poisson(grid: _Grid, gu, gv, c, prior, tol):
    n = grid.n
    ops, rhs, wts = [], [], []
    for key, g in (("u+", gu), ("v+", gv)):
        a, b, (ii, jj) = grid.pairs[key]
        di, dj = (0, 1) if key == "u+" else (1, 0)
        ops.append(_difference(n, a, b))
        rhs.append(0.5 * (g[ii, jj] + g[ii + di, jj + dj]))
        wts.append((0.5 * (c[ii, jj] + c[ii + di, jj + dj])) ** 2)
    D = sp.vstack(ops).tocsr()
    t = np.concatenate(rhs)
    wvec = np.concatenate(wts)
    A = (D.T @ sp.diags(wvec) @ D).tocsr()
    bvec = D.T @ (wvec * t)
    ncomp, labels = _components(grid)
    pinned = np.array([], dtype=np.int64)
    if prior is None:
        pinned = np.array([np.flatnonzero(labels == c)[0] for c in range(ncomp)])
    else:
        A, bvec = _add_prior(A, bvec, prior, grid)
    z, its, _, info = _solve_spd(A, bvec, None, tol=tol, pinned=pinned)
    res = float(np.sqrt(np.mean(wvec * (D @ z - t) ** 2))) if t.size else 0.0
    return z, its, res, ncomp, labels, info == 0


def _add_prior(A, bvec, prior, grid):
    zp, lam = prior
    zp = np.asarray(zp, dtype=np.float64)[grid.mask]
    ok = np.isfinite(zp)
    wvec = np.where(ok, lam, 0.0)
    return (A + sp.diags(wvec)).tocsr(), bvec + wvec * np.where(ok, zp, 0.0)


def _bilateral(grid: _Grid, gu, gv, c, prior, *, k: float, tol: float, max_iter: int,
               cg_tol: float, history: list, callback):
    """Bilateral normal integration (Cao et al. 2022) by IRLS; unknown per masked pixel.

    Each pixel contributes c (D^+- z - g) for the one-sided differences it has; the weights
    compare c D^- z with c D^+ z (the pixel's own scale c, as in the authors' code)."""
    n = grid.n
    ops, tg = {}, {}
    for key in ("u+", "u-", "v+", "v-"):
        a, b, (ii, jj) = grid.pairs[key]
        sgn = 1.0 if key.endswith("+") else -1.0
        g = gu if key.startswith("u") else gv
        # c-scaled one-sided difference in the direction, against c times the pixel's gradient
        ops[key] = sp.diags(c[ii, jj]) @ _difference(n, a, b) * sgn
        tg[key] = c[ii, jj] * g[ii, jj]
    # The weights pair the two one-sided differences of a pixel; index them per pixel.
    pix = {key: grid.pairs[key][0] for key in ops}
    ncomp, labels = _components(grid)
    pinned = np.array([np.flatnonzero(labels == c)[0] for c in range(ncomp)]) \
        if prior is None else np.array([], dtype=np.int64)
    w = {key: np.full(pix[key].size, 0.5) for key in ops}
    z = None
    ml = None
    total_its = 0
    energy_prev = None

    # A = sum_d D_d^T W_d D_d has a fixed sparsity pattern: assemble it once, then only its
    # values change with the weights (each equation adds c^2 w at (a, a), (b, b), -(a, b)...).
    rows, cols, src = [], [], []
    coef = {}
    for key in ops:
        a, b, (ii, jj) = grid.pairs[key]
        cc = c[ii, jj] ** 2
        coef[key] = cc
        rows.append(np.r_[a, b, a, b])
        cols.append(np.r_[a, b, b, a])
        src.append(np.r_[np.ones(a.size), np.ones(a.size), -np.ones(a.size), -np.ones(a.size)])
    rows, cols, sign = np.concatenate(rows), np.concatenate(cols), np.concatenate(src)
    # Entry of the CSR data array that each contribution lands in (duplicates summed).
    coo_to_csr = np.empty(rows.size, dtype=np.int64)
    order = np.lexsort((cols, rows))
    _, first = np.unique(rows[order] * n + cols[order], return_index=True)
    slot = np.zeros(rows.size, dtype=np.int64)
    slot[first] = 1
    coo_to_csr[order] = np.cumsum(slot) - 1
    uniq = np.unique(rows * n + cols)
    indptr = np.r_[0, np.cumsum(np.bincount(uniq // n, minlength=n))]
    indices = uniq % n
    rhs_pix = {key: grid.pairs[key] for key in ops}

    def system(wts):
        vals = np.concatenate([np.tile(wts[key] * coef[key], 4) for key in ops]) * sign
        data = np.bincount(coo_to_csr, weights=vals, minlength=uniq.size)
        A = sp.csr_matrix((data, indices, indptr), shape=(n, n))
        bvec = np.zeros(n)
        for key in ops:
            a, b, (ii, jj) = rhs_pix[key]
            sgn = 1.0 if key.endswith("+") else -1.0
            # D^T W (c g) with D = sgn c (z_b - z_a): + at b, - at a
            t = sgn * wts[key] * c[ii, jj] * tg[key]
            bvec += np.bincount(b, weights=t, minlength=n) - np.bincount(a, weights=t, minlength=n)
        if prior is not None:
            A, bvec = _add_prior(A, bvec, prior, grid)
        return A, bvec

    rounds = 0
    for rounds in range(1, max_iter + 1):
        A, bvec = system(w)
        # The multigrid hierarchy is rebuilt every _REBUILD rounds (the weights move, near 0
        # across discontinuities) and reused as a preconditioner in between.
        z, its, ml, _ = _solve_spd(A, bvec, z, tol=cg_tol, pinned=pinned,
                                   ml=None if (rounds - 1) % _REBUILD == 0 else ml)

        total_its += its
        # One-sided depth differences of every pixel, full-size, for the weights.
        diff = {key: ops[key] @ z for key in ops}
        energy = sum(float((w[key] * (diff[key] - tg[key]) ** 2).sum()) for key in ops)
        history.append(energy)
        for axis in ("u", "v"):
            dp = np.zeros(n)
            dm = np.zeros(n)
            dp[pix[axis + "+"]] = diff[axis + "+"]
            dm[pix[axis + "-"]] = diff[axis + "-"]
            # A missing neighbour counts as a zero difference, as in the authors' code: the
            # pixel's one existing equation then weighs less than 1/2 at the mask's edge.
            with np.errstate(over="ignore"):
                wp = 1.0 / (1.0 + np.exp(-k * (dm * dm - dp * dp)))  # sigmoid
            w[axis + "+"] = wp[pix[axis + "+"]]
            w[axis + "-"] = (1.0 - wp)[pix[axis + "-"]]
        if callback is not None:
            try:
                callback(rounds, energy)
            except StopIteration:
                break
        if energy_prev is not None and abs(energy_prev - energy) <= tol * max(energy_prev,
                                                                              1e-300):
            break
        energy_prev = energy
    num = sum(float((w[k_] * (ops[k_] @ z - tg[k_]) ** 2).sum()) for k_ in ops)
    den = sum(float(w[k_].sum()) for k_ in ops)
    res = float(np.sqrt(num / den)) if den > 0 else 0.0  # weighted RMS of c (D z - g)
    return z, rounds, total_its, res, ncomp, labels


# --------------------------------------------------------------------------- front door
def integrate(normals: Any, mask: Any = None, *, method: str | Callable | None = None,
              K: Any = None, prior: tuple[Any, float] | None = None, k: float = 2.0,
              tol: float | None = None, max_iter: int = 150,
              callback: Callable | None = None) -> IntegrationResult:
    """Depth from a normal map (see the module docstring for the formulation).

    Parameters
    ----------
    normals : array_like (H, W, 3)
        Unit normals in the camera frame of :mod:`reflectance.conventions`.
    mask : array_like (H, W) bool, optional
        Pixels to integrate; default all. A mask with several connected parts is integrated
        part by part (said in ``message``).
    method : {"fft", "dct", "poisson", "bilateral"} or callable, optional
        Default ``"poisson"`` with a mask that is not the full image, else ``"dct"``.
    K : (3, 3), optional
        Intrinsics (OpenCV, 0-based pixels): perspective integration of log depth.
    prior : (depth, weight), optional
        ``"poisson"`` / ``"bilateral"``: a depth map (NaN where unknown) fused with the normals
        with this weight per pixel, relative to one normal equation of unit ``c``. Perspective
        priors act on log depth; their weight is multiplied by ``f_x f_y`` there, because the
        perspective equations are scaled by ``c = sqrt(f_x f_y) |n . ray|``.
    k : float
        Bilateral sharpness (Cao et al.'s k; 2 there).
    tol : float, optional
        CG relative tolerance (poisson, default 1e-10) / relative energy change between
        reweighting rounds (bilateral, default 1e-4).
    max_iter : int
        Bilateral reweighting rounds at most.
    callback : callable, optional
        ``callback(round, energy)`` after each bilateral round; ``StopIteration`` stops it.

    Returns
    -------
    IntegrationResult

    Raises
    ------
    ValueError
        Wrong shapes, NaN inside the mask, an empty mask, normals with ``n_z <= 0``
        (orthographic) or perpendicular to the viewing ray (perspective), a bad ``K``.
    """
    t0 = time.perf_counter()
    n, m, K = _check_inputs(normals, mask, K)
    if method is None:
        method = "dct" if m.all() else "poisson"
    if callable(method):
        return method(n, m, K=K)
    if method not in INTEGRATION_METHODS:
        raise ValueError(f"method must be one of {INTEGRATION_METHODS} or a callable, got "
                         f"{method!r}")
    if prior is not None and method not in ("poisson", "bilateral"):
        raise ValueError(f"prior= is used by 'poisson' and 'bilateral', not {method!r}")
    if prior is not None:
        try:
            zp, lam = prior
            zp = np.asarray(zp, dtype=np.float64)
            lam = float(lam)
        except (TypeError, ValueError):
            raise ValueError("prior must be (depth (H, W), weight)") from None
        if zp.shape != m.shape or not (lam > 0 and np.isfinite(lam)):
            raise ValueError(f"prior must be (depth of shape {m.shape}, weight > 0)")
        if K is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                zp = np.where(zp > 0, np.log(zp), np.nan)
            lam *= K[0, 0] * K[1, 1]  # the scale of the perspective equations (see above)
        prior = (zp, lam)
    gu, gv, c = normals_to_log_gradients(n, m, K)
    history: list = []
    ncomp = 1
    labels = None
    ok = True
    if method in ("fft", "dct"):
        z_full = _fft(gu, gv) if method == "fft" else _dct(gu, gv)
        z_full = np.where(m, z_full, np.nan)
        its, res = 0, float("nan")
        grid = None
    else:
        grid = _grid(m)
        if method == "poisson":
            z, its, res, ncomp, labels, ok = _poisson(grid, gu, gv, c, prior,
                                                      1e-10 if tol is None else tol)
        else:
            z, rounds, cg_its, res, ncomp, labels = _bilateral(
                grid, gu, gv, c, prior, k=k, tol=1e-4 if tol is None else tol, max_iter=max_iter,
                cg_tol=_CG_TOL_BILATERAL, history=history, callback=callback)
            its = rounds
        z_full = np.full(m.shape, np.nan)
        z_full[m] = z
    # The free constant: mean 0 (orthographic) or geometric mean 1 (perspective) per part.
    if prior is None:
        if grid is not None and ncomp > 1:
            for c in range(ncomp):
                sel = np.zeros(m.shape, bool)
                sel[m] = labels == c
                z_full[sel] -= z_full[sel].mean()
        else:
            z_full[m] -= z_full[m].mean()
    depth = np.exp(z_full) if K is not None else z_full
    msg = f"{method}: integrated {int(m.sum())} pixels"
    if ncomp > 1:
        msg += f" in {ncomp} connected parts, each up to its own " + \
            ("scale" if K is not None else "constant")
        log.info(msg)
    if not ok:
        msg += "; conjugate gradients did not reach the tolerance"
    return IntegrationResult(depth=depth, success=bool(ok and np.isfinite(depth[m]).all()),
                             message=msg, iterations=int(its), residual=res, components=ncomp,
                             method=method, perspective=K is not None, history=history,
                             time=time.perf_counter() - t0)
