"""Model-based photometric stereo: batched per-pixel Levenberg-Marquardt in torch.

Per pixel the unknowns are the normal (two tangent-plane coordinates about the current estimate,
re-centred after every step) and a scale ``s``; the residual over the K lights is
``s * model.radiance(n, l_k) - i_k``. Jacobians come from forward-mode automatic differentiation
(two dual passes for the normal; ``d r / d s`` is the radiance itself), so any model of
:mod:`reflectance` works. Material parameters shared by the whole object (``fit=``) are updated
between the per-pixel steps by one damped Gauss-Newton step on the total cost.
"""

from __future__ import annotations

import copy
import logging

import numpy as np

from reflectance import Wolff

log = logging.getLogger(__name__)


def _tangents(n):
    import torch

    a = torch.where(n[:, 2:3].abs() < 0.9, torch.tensor([0.0, 0.0, 1.0], dtype=n.dtype,
                                                        device=n.device).expand_as(n),
                    torch.tensor([1.0, 0.0, 0.0], dtype=n.dtype, device=n.device).expand_as(n))
    t1 = torch.linalg.cross(n, a)
    t1 = t1 / t1.norm(dim=1, keepdim=True)
    t2 = torch.linalg.cross(n, t1)
    return t1, t2


def _with_params(model, values: dict):
    """A shallow copy of ``model`` whose fields hold ``values`` (tensors allowed, unvalidated)."""
    m = copy.copy(model)
    for k, v in values.items():
        object.__setattr__(m, k, v)
    return m


def fit_model(I3, L, n0, alb0, ok, model, *, fit, device, dtype, max_iter, callback):
    import torch
    import torch.autograd.forward_ad as fwAD

    dt = torch.float64 if dtype is None else dtype
    dev = torch.device("cpu") if device is None else torch.device(device)
    I = I3 if I3.ndim == 2 else I3.mean(axis=-1)  # (K, M) grey
    # The reported albedo is s times the model's own scale (its albedo; Wolff's rho). Wolff's
    # constant mode is fitted in shape mode (rho = 1), whose s is then already s * rho.
    report_scale = float(getattr(model, "albedo", 1.0))
    constant_wolff = isinstance(model, Wolff) and model.mode == "constant"
    if isinstance(model, Wolff):
        if "n" in fit and model.mode == "geometric":
            raise ValueError("fit=('n',) needs Wolff mode 'constant' or 'shape'")
        if constant_wolff:
            model = Wolff(n=model.n, p=model.p, mode="shape")
    Lt = torch.as_tensor(L, dtype=dt, device=dev)
    It = torch.as_tensor(I.T, dtype=dt, device=dev)  # (M, K)
    n = torch.as_tensor(np.where(ok[:, None], n0, [0.0, 0.0, 1.0]), dtype=dt, device=dev)
    n = n / n.norm(dim=1, keepdim=True)
    glob = {k: torch.tensor(float(getattr(model, k)), dtype=dt, device=dev) for k in fit}

    def radiance(nn, g):
        mdl = _with_params(model, g) if g else model
        return mdl.radiance(nn, Lt).T  # (M, K)

    R = radiance(n, glob)
    s = (R * It).sum(1) / (R * R).sum(1).clamp_min(torch.finfo(dt).tiny)
    lam = torch.full((n.shape[0],), 1e-3, dtype=dt, device=dev)
    cost = ((s[:, None] * R - It) ** 2).sum(1)
    history = [float(cost.mean())]
    eye = torch.eye(3, dtype=dt, device=dev)
    # Active set: a pixel stops once its fit no longer improves (relative decrease below
    # 1e-9, or a cost below 1e-24 of its signal), so late iterations cost little.
    energy = (It * It).sum(1).clamp_min(torch.finfo(dt).tiny)
    active = torch.arange(n.shape[0], device=dev)
    for it in range(max_iter):
        if active.numel() == 0:
            break
        na, sa, Ra, Ia, lama, ca = n[active], s[active], R[active], It[active], lam[active], \
            cost[active]
        t1, t2 = _tangents(na)
        jac = []
        for t in (t1, t2):
            with fwAD.dual_level():
                eps = fwAD.make_dual(torch.zeros_like(sa), torch.ones_like(sa))
                nd = na + eps[:, None] * t
                nd = nd / nd.norm(dim=1, keepdim=True)
                out = radiance(nd, glob)
                jac.append(fwAD.unpack_dual(out).tangent * sa[:, None])
        jac.append(Ra)
        J = torch.stack(jac, dim=-1)  # (M, K, 3)
        r = sa[:, None] * Ra - Ia
        JtJ = J.transpose(1, 2) @ J
        g = (J.transpose(1, 2) @ r[..., None])[..., 0]
        diag = torch.diagonal(JtJ, dim1=1, dim2=2).clamp_min(1e-12)
        A = JtJ + lama[:, None, None] * torch.diag_embed(diag) + 1e-15 * eye
        step = -torch.linalg.solve(A, g[..., None])[..., 0]
        n_new = na + step[:, :1] * t1 + step[:, 1:2] * t2
        n_new = n_new / n_new.norm(dim=1, keepdim=True)
        s_new = sa + step[:, 2]
        finite = torch.isfinite(n_new).all(1) & torch.isfinite(s_new)  # a failed solve
        n_new = torch.where(finite[:, None], n_new, na)
        s_new = torch.where(finite, s_new, sa)
        R_new = radiance(n_new, glob)
        c_new = ((s_new[:, None] * R_new - Ia) ** 2).sum(1)
        better = (c_new < ca) & finite
        n[active] = torch.where(better[:, None], n_new, na)
        s[active] = torch.where(better, s_new, sa)
        R[active] = torch.where(better[:, None], R_new, Ra)
        c_kept = torch.where(better, c_new, ca)
        cost[active] = c_kept
        lam[active] = torch.where(better, lama / 3, lama * 4).clamp(1e-9, 1e9)
        done = (better & (ca - c_new <= 1e-9 * ca)) | (c_kept <= 1e-24 * energy[active]) \
            | (lam[active] >= 1e9)
        if glob:
            glob, R, cost = _update_globals(radiance, n, s, It, glob, R, cost, fwAD)
            if it < 5:
                done = torch.zeros_like(done)  # keep every pixel while the material moves
        active = active[~done]
        history.append(float(cost.mean()))
        if callback is not None:
            try:
                callback(it, history[-1])
            except StopIteration:
                break
    final = model
    params = {}
    if glob:
        params = {k: float(v) for k, v in glob.items()}
        final = type(model)(**{**model.params(), **params})
    if constant_wolff:
        final = Wolff(n=final.n, p=final.p, mode="constant")
    n_np = n.detach().cpu().numpy()
    s_np = s.detach().cpu().numpy()
    ok_out = np.isfinite(n_np).all(1) & np.isfinite(s_np) & (s_np > 0)
    alb = s_np * report_scale
    if I3.ndim == 3:  # per-channel albedo: scale each channel on the fitted shading
        Rn = R.detach().cpu().numpy().T  # (K, M)
        den = (Rn * Rn).sum(0)
        alb = np.einsum("km,kmc->mc", Rn, I3) / np.where(den > 0, den, 1)[:, None] * report_scale
    inliers = np.ones(I.shape, bool)
    return n_np, alb, ok_out, final, params, history, inliers


def _update_globals(radiance, n, s, It, glob, R, cost, fwAD):
    """One damped Gauss-Newton step per shared parameter, kept if the total cost falls."""
    import torch

    for key in list(glob):
        with fwAD.dual_level():
            dual = {**glob, key: fwAD.make_dual(glob[key], torch.ones_like(glob[key]))}
            out = radiance(n, dual)
            jg = fwAD.unpack_dual(out).tangent * s[:, None]
        r = s[:, None] * R - It
        den = (jg * jg).sum()
        if not torch.isfinite(den) or den <= 0:
            continue
        delta = -(jg * r).sum() / den
        for damp in (1.0, 0.5, 0.25, 0.1):
            trial = {**glob, key: glob[key] + damp * delta}
            R_t = radiance(n, trial)
            cost_t = ((s[:, None] * R_t - It) ** 2).sum(1)
            if cost_t.sum() < cost.sum():
                glob, R, cost = trial, R_t, cost_t
                break
    return glob, R, cost
