"""Model-based photometric stereo with a specular lobe: per-pixel diffuse and specular weights.

Per pixel the radiance is ``a * R_d(n) + b * R_s(n)`` with ``R_d`` the diffuse model at unit
albedo and ``R_s`` the specular lobe at unit weight. For a fixed normal the weights ``a, b >= 0``
are the closed-form solution of a 2x2 non-negative (weighted) least-squares problem; the normal is
found by Levenberg-Marquardt on the projected residual (variable projection; the Jacobian is
the derivative of the projected prediction, weights included, by forward differences in
:mod:`sfs._ps_jacobian`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from reflectance import Wolff
from reflectance._base import Dichromatic

from ._ps_jacobian import (
    blockwise,
    gauss_newton_step,
    lm_done,
    lm_report,
    step_tol,
    tangent_basis,
    tangent_derivatives,
)

__all__ = ["split_specular", "nnls2", "SpecularProblem", "pixel_views"]


def pixel_views(K, mask):
    """Unit directions toward a pinhole camera of intrinsics ``K`` from the pixel centres of
    ``mask`` (row-major order), in the library's frame (x right, y up, z toward the camera).

    The ray through pixel (u, v) is ``K^-1 [u, v, 1]`` in OpenCV's frame (y down, z forward);
    flipping y and z and reversing it gives the direction back toward the camera.
    """
    rows, cols = np.nonzero(mask)
    ray = np.stack([cols, rows, np.ones_like(cols)], -1).astype(np.float64) @ np.linalg.inv(K).T
    view = np.stack([-ray[:, 0], ray[:, 1], ray[:, 2]], -1)
    return view / np.linalg.norm(view, axis=1, keepdims=True)


def split_specular(model):
    """``(diffuse, specular)``: the parts of a model with a specular lobe at unit albedo and unit
    weight (Wolff's constant mode in shape mode, rho = 1), or None for a model without one.

    The fitted per-pixel weights of these parts are the reported albedo and specular weight.
    """
    from reflectance.ggx import WolffGGX

    if isinstance(model, WolffGGX):
        d, s = model.diffuse, model.specular_lobe
    elif isinstance(model, Dichromatic):
        d, s = model.diffuse, model.specular
    else:
        return None
    if isinstance(d, Wolff) and d.mode == "constant":
        d = Wolff(n=d.n, p=d.p, mode="shape")
    elif "albedo" in {f.name for f in dataclasses.fields(d)}:
        d = dataclasses.replace(d, albedo=1.0)
    if "albedo" in {f.name for f in dataclasses.fields(s)}:
        s = dataclasses.replace(s, albedo=1.0)
    return d, s


def nnls2(Rd, Rs, It, W):
    """Per-pixel weights ``(a, b) >= 0`` minimising ``sum W (a Rd + b Rs - I)^2`` (torch, (M, K)
    inputs; returns (M,) each)."""
    import torch

    tiny = torch.finfo(Rd.dtype).tiny
    WRd, WRs = W * Rd, W * Rs
    a11, a12, a22 = (WRd * Rd).sum(1), (WRd * Rs).sum(1), (WRs * Rs).sum(1)
    b1, b2 = (WRd * It).sum(1), (WRs * It).sum(1)
    det = a11 * a22 - a12 * a12
    # Nearly collinear bases (det relative to the diagonal): the unconstrained solve is unsafe.
    good = det > 1e-12 * a11 * a22
    dsafe = torch.where(good, det, torch.ones_like(det))
    a = (a22 * b1 - a12 * b2) / dsafe
    b = (a11 * b2 - a12 * b1) / dsafe
    inside = good & (a >= 0) & (b >= 0)
    # On the boundary: one weight zero, the other its one-dimensional non-negative solution.
    a_only = (b1 / a11.clamp_min(tiny)).clamp_min(0)
    b_only = (b2 / a22.clamp_min(tiny)).clamp_min(0)
    # Cost reduction of each one-term fit: a11 a^2 - 2 b1 a (relative to a = b = 0).
    ca = a11 * a_only * a_only - 2 * b1 * a_only
    cb = a22 * b_only * b_only - 2 * b2 * b_only
    use_a = ca <= cb
    a = torch.where(inside, a, torch.where(use_a, a_only, torch.zeros_like(a)))
    b = torch.where(inside, b, torch.where(use_a, torch.zeros_like(b), b_only))
    return a, b


class SpecularProblem:
    """The per-pixel problem ``a R_d(n) + b R_s(n)`` for fixed material parameters.

    ``solve`` mirrors :class:`sfs._ps_model._Problem`'s: it returns ``(n, ab, P, cost)`` with
    ``ab`` (M, 2) the weights and ``P`` (M, K) the prediction.
    """

    def __init__(self, diffuse, specular, L, dt, dev):
        import torch

        self.diffuse, self.specular = diffuse, specular
        self.L = torch.as_tensor(L, dtype=dt, device=dev)
        self.dt, self.dev = dt, dev
        self.iterations = 0

    def bases(self, n, V=None):
        """``(R_d, R_s)``, each (M, K), at normals ``n`` (M, 3) seen from ``V`` (M, 3) or the
        orthographic view."""
        return blockwise(self._bases, self.L.shape[0], n, V)

    def _bases(self, n, V):
        v = (0.0, 0.0, 1.0) if V is None else V
        return self.diffuse.radiance(n, self.L, v).T, self.specular.radiance(n, self.L, v).T

    def _projected(self, n, It, W, V):
        """The prediction (M, K) with the weights projected out (a function of ``n`` alone)."""
        rd, rs = self._bases(n, V)
        a, b = nnls2(rd, rs, It, W)
        return a[:, None] * rd + b[:, None] * rs

    def _project(self, n, It, W, V):
        Rd, Rs = self.bases(n, V)
        a, b = nnls2(Rd, Rs, It, W)
        P = a[:, None] * Rd + b[:, None] * Rs
        return a, b, P, (W * (P - It) ** 2).sum(1)

    def solve(self, n, s, It, *, max_iter, callback=None, history=None, W=None, V=None):
        """Levenberg-Marquardt on the normals from ``n``; ``s`` is unused (the weights are
        projected out). ``self.stopped`` tells whether the callback stopped it."""
        import torch

        dt, dev = self.dt, self.dev
        n = n.clone()
        if W is None:
            W = torch.ones_like(It)
        a, b, P, cost = self._project(n, It, W, V)
        lam = torch.full((n.shape[0],), 1e-3, dtype=dt, device=dev)
        energy = (W * It * It).sum(1).clamp_min(torch.finfo(dt).tiny)
        active = torch.arange(n.shape[0], device=dev)
        self.stopped = False
        if history is not None and self.iterations == 0:
            history.append(float(cost.mean()))
        for _ in range(max_iter):
            if active.numel() == 0:
                break
            na, Ia, Wa, lama, ca = n[active], It[active], W[active], lam[active], cost[active]
            aa, ba, Pa = a[active], b[active], P[active]
            Va = None if V is None else V[active]
            t1, t2 = tangent_basis(na)
            # The full projected Jacobian, the weights' derivatives included.
            J = torch.stack(tangent_derivatives(self._projected, self.L.shape[0], na, (t1, t2),
                                                Ia, Wa, Va, at=Pa), dim=-1)  # (M, K, 2)
            r = Pa - Ia
            JW = J * Wa[..., None]
            JtJ = JW.transpose(1, 2) @ J
            g = (JW.transpose(1, 2) @ r[..., None])[..., 0]
            diag = torch.diagonal(JtJ, dim1=1, dim2=2).clamp_min(1e-12)
            A = JtJ + lama[:, None, None] * torch.diag_embed(diag)
            step = -torch.linalg.solve(A, g[..., None])[..., 0]
            gn, gn_ok = gauss_newton_step(JtJ, g)  # tests convergence (see sfs._ps_model)
            n_new = na + step[:, :1] * t1 + step[:, 1:2] * t2
            n_new = n_new / n_new.norm(dim=1, keepdim=True)
            finite = torch.isfinite(n_new).all(1)
            n_new = torch.where(finite[:, None], n_new, na)
            a_new, b_new, P_new, c_new = self._project(n_new, Ia, Wa, Va)
            better = (c_new < ca) & finite
            n[active] = torch.where(better[:, None], n_new, na)
            a[active] = torch.where(better, a_new, aa)
            b[active] = torch.where(better, b_new, ba)
            P[active] = torch.where(better[:, None], P_new, Pa)
            c_kept = torch.where(better, c_new, ca)
            cost[active] = c_kept
            lam[active] = torch.where(better, lama / 3, lama * 4).clamp(1e-9, 1e9)
            active = active[~lm_done(better, ca, c_new, c_kept, energy[active], lam[active],
                                     gn_ok & (gn.norm(dim=1) <= step_tol(dt)))]
            if lm_report(self, cost, history, callback):
                self.stopped = True
                break
        return n, torch.stack([a, b], dim=1), P, cost
