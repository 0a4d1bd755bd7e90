"""Model-based photometric stereo: batched per-pixel Levenberg-Marquardt in torch.

Per pixel the unknowns are the normal (two tangent-plane coordinates about the current estimate,
re-centred after every step) and a scale ``s``; the residual over the K lights is
``s * model.radiance(n, l_k) - i_k``. Jacobians are forward differences of the model's radiance
(:mod:`sfs._ps_jacobian`, over pixel blocks; ``d r / d s`` is the radiance itself), so any model
of :mod:`reflectance` works. A pixel leaves the active set once its fit stops improving. Full
Oren-Nayar's radiance is ``a X(n) + a^2 Y(n)`` in its albedo ``a`` (the interreflection term):
there ``s`` is the albedo itself and the residual is that quadratic.

Material parameters shared by the object (``fit=``) are estimated by variable projection: the
per-pixel problem is solved for each trial value on a subset of pixels, and the profiled cost is
minimised over the parameter (bounded Brent search), one parameter after the other; the final
per-pixel solve then uses the estimate.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar

from reflectance import OrenNayar, Wolff, WolffOrenNayar

from ._ps_jacobian import (
    blockwise,
    gauss_newton_step,
    lm_done,
    lm_report,
    step_tol,
    tangent_basis,
    tangent_derivatives,
)
from ._ps_specular import SpecularProblem, split_specular

log = logging.getLogger(__name__)

# Search ranges of the parameters that fit= may estimate.
_BOUNDS = {"n": (1.05, 3.0), "sigma": (0.0, 1.2), "p": (0.05, 1.0), "roughness": (0.02, 1.0)}
_SUBSET = 3000
_XATOL = 1e-4  # the bounded search's tolerance on a parameter
_XATOL_SPECULAR = 1e-3  # the same for the specular models (each trial costs more)


class _Problem:
    """The per-pixel problem for one model (fixed material parameters)."""

    def __init__(self, model, L, dt, dev):
        import torch

        self.model = model
        self.L = torch.as_tensor(L, dtype=dt, device=dev)
        self.dt, self.dev = dt, dev
        self.iterations = 0  # over every solve, for the callback's numbering

    def radiance(self, n, V=None):
        """The radiance (M, K) at normals ``n`` (M, 3) seen from ``V`` (M, 3; perspective) or
        the orthographic view."""
        return blockwise(self._radiance, self.L.shape[0], n, V)

    def _radiance(self, n, V):
        v = (0.0, 0.0, 1.0) if V is None else V
        return self.model.radiance(n, self.L, v).T

    def predict(self, s, R):
        """The prediction (M, K) of scales ``s`` (M,) on the radiance ``R`` of :meth:`radiance`
        (linear in ``R``: it maps the radiance's tangents to the prediction's)."""
        return s[:, None] * R

    def d_scale(self, s, R):
        """The prediction's derivative in ``s``."""
        return R

    def start_scale(self, R, It, W):
        """The scale that the prediction starts from (weighted least squares)."""
        import torch

        return (W * R * It).sum(1) / (W * R * R).sum(1).clamp_min(torch.finfo(R.dtype).tiny)

    def lit(self, R):
        """Observations the model lights (M, K) bool."""
        return R > 0

    def solve(self, n, s, It, *, max_iter, callback=None, history=None, W=None, V=None):
        """Levenberg-Marquardt from (n, s); returns (n, s, R, cost); ``self.stopped`` tells
        whether the callback stopped it."""
        import torch

        dt, dev = self.dt, self.dev
        n, s = n.clone(), s.clone()
        R = self.radiance(n, V)
        if W is None:  # unweighted: every observation counts once
            W = torch.ones_like(It)
        if s is None or not torch.isfinite(s).all():
            s = self.start_scale(R, It, W)
        cost = (W * (self.predict(s, R) - It) ** 2).sum(1)
        lam = torch.full((n.shape[0],), 1e-3, dtype=dt, device=dev)
        eye = torch.eye(3, dtype=dt, device=dev)
        energy = (W * It * It).sum(1).clamp_min(torch.finfo(dt).tiny)
        active = torch.arange(n.shape[0], device=dev)
        self.stopped = False
        if history is not None and self.iterations == 0:  # the start, once over the rounds
            history.append(float(cost.mean()))
        for _ in range(max_iter):
            if active.numel() == 0:
                break
            na, sa, Ra, Ia, lama, ca, Wa = (n[active], s[active], R[active], It[active],
                                            lam[active], cost[active], W[active])
            Va = None if V is None else V[active]
            t1, t2 = tangent_basis(na)
            jac = [self.predict(sa, d) for d in
                   tangent_derivatives(self._radiance, self.L.shape[0], na, (t1, t2), Va,
                                       at=Ra)]
            jac.append(self.d_scale(sa, Ra))
            J = torch.stack(jac, dim=-1)  # (M, K, 3)
            r = self.predict(sa, Ra) - Ia
            JW = J * Wa[..., None]
            JtJ = JW.transpose(1, 2) @ J
            g = (JW.transpose(1, 2) @ r[..., None])[..., 0]
            diag = torch.diagonal(JtJ, dim1=1, dim2=2).clamp_min(1e-12)
            A = JtJ + lama[:, None, None] * torch.diag_embed(diag) + 1e-15 * eye
            step = -torch.linalg.solve(A, g[..., None])[..., 0]
            n_new = na + step[:, :1] * t1 + step[:, 1:2] * t2
            n_new = n_new / n_new.norm(dim=1, keepdim=True)
            s_new = sa + step[:, 2]
            finite = torch.isfinite(n_new).all(1) & torch.isfinite(s_new)  # a failed solve
            n_new = torch.where(finite[:, None], n_new, na)
            s_new = torch.where(finite, s_new, sa)
            R_new = self.radiance(n_new, Va)
            c_new = (Wa * (self.predict(s_new, R_new) - Ia) ** 2).sum(1)
            better = (c_new < ca) & finite
            n[active] = torch.where(better[:, None], n_new, na)
            s[active] = torch.where(better, s_new, sa)
            R[active] = torch.where(better.view((-1,) + (1,) * (Ra.dim() - 1)), R_new, Ra)
            c_kept = torch.where(better, c_new, ca)
            cost[active] = c_kept
            lam[active] = torch.where(better, lama / 3, lama * 4).clamp(1e-9, 1e9)
            # Converged: no longer improving (relative 1e-9), a negligible cost or Gauss-Newton
            # step (below the data's rounding floor every step is rejected and would only raise
            # lambda; the damped step is small whenever lambda is large), or stuck.
            gn, ok = gauss_newton_step(JtJ, g)
            tol = step_tol(dt)
            tiny_step = ok & (gn[:, :2].norm(dim=1) <= tol) & (gn[:, 2].abs() <= tol * sa.abs())
            active = active[~lm_done(better, ca, c_new, c_kept, energy[active], lam[active],
                                     tiny_step)]
            if lm_report(self, cost, history, callback):
                self.stopped = True
                break
        return n, s, R, cost


def quadratic_albedo(model) -> bool:
    """Whether the model's radiance is ``a X(n) + a^2 Y(n)`` in its albedo ``a`` (full
    Oren-Nayar's interreflection term), so that the albedo is fitted as the model's own."""
    return isinstance(model, OrenNayar) and model.variant == "full" and model.sigma > 0


def albedo_parts(model, n, L, v):
    """``(X, Y)``, each (K, M): the radiance at albedo ``a`` is ``a X + a^2 Y`` (numpy or torch,
    as ``n``); from the radiance at albedos 1 and 2."""
    r1 = _with(model, albedo=1.0).radiance(n, L, v)
    y = _with(model, albedo=2.0).radiance(n, L, v) / 2 - r1
    return r1 - y, y


def pixel_radiance(model, n, L, v, a):
    """Radiance (K, M) of pixels of normals ``n`` (M, 3) whose reported albedo is ``a`` (M,),
    for a model without a specular lobe (numpy)."""
    if quadratic_albedo(model):
        x, y = albedo_parts(model, n, L, v)
        return x * a + y * (a * a)
    # Wolff's geometric mode has no albedo of its own: the reported albedo is the scale itself.
    geometric = isinstance(model, Wolff) and model.mode == "geometric"
    ref = 1.0 if geometric else getattr(model, "albedo", None) or getattr(model, "rho", 1.0)
    return model.radiance(n, L, v) * (a / ref)


class _QuadraticProblem(_Problem):
    """The per-pixel problem ``a X(n) + a^2 Y(n)`` with ``a`` the model's albedo per pixel;
    :meth:`radiance` returns ``X`` and ``Y`` stacked (M, K, 2)."""

    def _radiance(self, n, V):
        import torch

        v = (0.0, 0.0, 1.0) if V is None else V
        x, y = albedo_parts(self.model, n, self.L, v)
        return torch.stack([x.T, y.T], dim=-1)

    def predict(self, s, R):
        return s[:, None] * R[..., 0] + (s * s)[:, None] * R[..., 1]

    def d_scale(self, s, R):
        return R[..., 0] + 2 * s[:, None] * R[..., 1]

    def start_scale(self, R, It, W):
        return super().start_scale(R[..., 0], It, W)

    def lit(self, R):
        return R[..., 0] > 0


def quadratic_albedo_per_channel(X, Y, I3, a0, *, iterations=30):
    """Per-channel albedos (M, C) solving ``a X + a^2 Y = I`` in least squares for fixed normals
    (Gauss-Newton from ``a0`` (M,)); ``X``, ``Y`` (K, M), ``I3`` (K, M, C)."""
    a = np.repeat(np.asarray(a0, float)[:, None], I3.shape[-1], axis=1)
    X, Y = X[..., None], Y[..., None]
    for _ in range(iterations):
        d = X + 2 * a * Y
        r = a * X + a * a * Y - I3
        den = (d * d).sum(0)
        a = a - (d * r).sum(0) / np.where(den > 0, den, 1.0)
    return a


def _with(model, **values):
    return type(model)(**{**model.params(), **values})


@dataclass
class ModelFit:
    """What :func:`fit_model` found, per masked pixel (M of them)."""

    normals: np.ndarray  # (M, 3)
    albedo: np.ndarray  # (M,) or (M, C)
    ok: np.ndarray  # (M,) bool
    model: Any  # the model with its fitted parameters
    params: dict
    history: list
    inliers: np.ndarray  # (K, M) bool
    stopped: bool  # by the callback
    at_bound: tuple = ()  # fitted parameters that ran to their search bounds
    specular: np.ndarray | None = None  # (M,) per-pixel specular weight (specular models)


# Robust rounds: Tukey's biweight (95% efficiency) on MAD-scaled model residuals.
_TUKEY_C = 4.685
_ROUNDS = 4
# A cast shadow the model cannot predict pulls a normal toward the shadowed lights' horizon,
# and where a third of the lit lights are shadowed the weights cannot tell it: observations
# below this fraction of their pixel's 90th-percentile brightness are left out of every round
# of the per-pixel fit (DiLiGenT cat rendered with cast shadows: 0.88 -> 0.76 deg; real ball,
# Wolff: 1.24 -> 1.15), not of the fit= profiles.
_DARK = 0.1
# Restarts (:func:`_restart`): a pixel whose residual scale is this many times the image's
# median starts again from normals tilted by this angle.
_RESTART_SCALE = 3.0
_RESTART_TILT = np.radians(20.0)


def mad_scale(r, seen, scale_floor):
    """Per-pixel scale (M,) of residuals ``r`` (M, K): 1.4826 times the MAD of the residuals of
    the observations ``seen`` (lit by the model or bright in the image; torch), at least
    ``scale_floor``."""
    import torch

    mad = torch.nan_to_num(torch.where(seen, r.abs(), torch.nan).nanmedian(dim=1).values,
                           nan=0.0)
    return torch.maximum(1.4826 * mad, scale_floor)


def _biweight(r, scale):
    import torch

    u = r / (_TUKEY_C * scale[:, None])
    return torch.where(u.abs() < 1, (1 - u * u) ** 2, torch.zeros_like(u))


def tukey_weights(r, seen, scale_floor):
    """Tukey's biweight of residuals ``r`` (M, K), scaled per pixel by :func:`mad_scale`."""
    return _biweight(r, mad_scale(r, seen, scale_floor))


def _tukey_objective(r, keep, scale):
    """Tukey's loss (M,) at a fixed scale per pixel, over the observations ``keep``."""
    import torch

    u = r / (_TUKEY_C * scale[:, None])
    rho = torch.where(u.abs() < 1, 1 - (1 - u * u) ** 3, torch.ones_like(u))
    return (keep * rho).sum(1)


def _restart(work, n, s, R, It, V, floor, bright, max_iter):
    """Pixels whose residual scale is ``_RESTART_SCALE`` times the image's median start again
    from their normal and from it tilted ``_RESTART_TILT`` six ways, each candidate refitted the
    same way (two rounds on the bright observations at the image's median scale); the lowest
    Tukey loss at that common scale wins. A wrong minimum
    where the model explains a cast shadow by the normal's horizon fits the remaining lights
    badly, which shows there."""
    import torch

    prob = work.prob
    scale = mad_scale(work.prediction(s, R) - It, work.lit(R) | (It > floor[:, None]), floor)
    common = scale.median()
    # Flagged on the absolute scale: a pixel flagged for being bright (noise growing with the
    # signal) keeps its own solution, refitted as the candidates are (relative to brightness,
    # the flag missed half the shadowed pixels of tests/test_ps_specular.py's peaks).
    sus = torch.nonzero(scale > _RESTART_SCALE * common).flatten()
    if sus.numel() == 0:
        return n, s, R
    Is, Bs = It[sus], bright[sus]
    Vs = None if V is None else V[sus]
    sig = torch.full((sus.numel(),), float(common), dtype=It.dtype, device=It.device)
    few = (Bs > 0).sum(1) <= 3  # too few bright observations to weigh: all the bright ones
    ns0, ss0 = n[sus], s[sus]
    t1, t2 = tangent_basis(ns0)
    tilt = _RESTART_TILT
    best = ns = ss = Rs = None
    for az in [None, *np.arange(6) * (np.pi / 3)]:
        if az is None:  # the current solution, refitted as the others are
            nc = ns0
        else:
            nc = np.cos(tilt) * ns0 + np.sin(tilt) * (np.cos(az) * t1 + np.sin(az) * t2)
            nc = nc / nc.norm(dim=1, keepdim=True)
        sc = ss0.clone() if az is None else torch.full_like(ss0, float("nan"))
        Wc = Bs
        for _ in range(2):
            nc, sc, Rc, _ = prob.solve(nc, sc, Is, max_iter=max_iter, W=Wc, V=Vs)
            rc = work.prediction(sc, Rc) - Is
            Wc = torch.where(few[:, None], Bs, Bs * _biweight(rc, sig))
        obj = _tukey_objective(rc, Bs, sig)
        obj = torch.where(torch.isfinite(nc).all(1), obj, torch.full_like(obj, float("inf")))
        if best is None:
            best, ns, ss, Rs = obj, nc, sc, Rc
            continue
        better = obj < best
        best = torch.where(better, obj, best)
        ns = torch.where(better[:, None], nc, ns)
        ss = torch.where(better.view((-1,) + (1,) * (ss.dim() - 1)), sc, ss)
        Rs = torch.where(better.view((-1,) + (1,) * (Rs.dim() - 1)), Rc, Rs)
    moved = int((torch.linalg.vector_norm(ns - ns0, dim=1) > 1e-3).sum())
    n, s, R = n.clone(), s.clone(), R.clone()
    n[sus], s[sus], R[sus] = ns, ss, Rs
    log.info("restarts: %d pixels, %d moved more than 1e-3 rad", sus.numel(), moved)
    return n, s, R


def bright_observations(I):
    """(K, M) bool: observations brighter than ``_DARK`` times their pixel's 90th-percentile
    brightness (numpy); the others may be shadows, cast or attached, and are left out."""
    return I > _DARK * np.quantile(I, 0.9, axis=0)[None]


def _reweight(r, seen, floor, bright):
    """The next round's weights: Tukey's on the residuals ``r``, dark observations left out."""
    W = tukey_weights(r, seen, floor)
    return _redundant(W if bright is None else W * bright)


def _redundant(W):
    """Weights where a pixel keeps more observations than its 3 unknowns; all ones elsewhere
    (nothing can be told an outlier there)."""
    few = (W > 0).sum(dim=1) <= 3
    return W.masked_fill(few[:, None], 1.0)


def _check_fit(model, fit):
    specular = split_specular(model) is not None
    mode = getattr(model, "mode", None)
    if isinstance(model, Wolff) or specular and mode is not None:
        if "n" in fit and mode == "geometric":
            raise ValueError("fit=('n',) needs Wolff mode 'constant' or 'shape'")
        if "p" in fit and mode != "geometric":
            raise ValueError(f"fit: 'p' cannot be estimated in Wolff's {mode!r} mode, where it "
                             "only scales the albedo (the per-pixel scale absorbs it); use "
                             "mode='geometric'")
    for name in fit:
        supported = (name in ("n", "p", "roughness") and specular and mode is not None) or \
            (name in ("n", "p", "sigma") and isinstance(model, (Wolff, OrenNayar,
                                                                WolffOrenNayar)))
        if not supported:
            raise ValueError(f"fit: {name!r} of {model.name!r} cannot be estimated "
                             "(supported: Wolff n and p, Oren-Nayar sigma, wolff-ggx n, p and "
                             "roughness)")


class _Working:
    """The per-pixel problem of a model, and how its fitted weights map to the reported ones."""

    def __init__(self, model, L, dt, dev):
        parts = split_specular(model)
        self.specular = parts is not None
        if self.specular:
            self.d_scale = 1.0
            self.prob = SpecularProblem(*parts, L, dt, dev)
        elif quadratic_albedo(model):  # the scale is the albedo itself
            self.d_scale = 1.0
            self.prob = _QuadraticProblem(model, L, dt, dev)
        else:
            constant = isinstance(model, Wolff) and model.mode == "constant"
            # Wolff's constant mode is fitted in shape mode (rho = 1): the scale s is s * rho.
            work = Wolff(n=model.n, p=model.p, mode="shape") if constant else model
            self.d_scale = 1.0 if constant else float(getattr(model, "albedo", 1.0))
            self.prob = _Problem(work, L, dt, dev)

    def prediction(self, s, R):
        return R if self.specular else self.prob.predict(s, R)

    def lit(self, R):
        return R > 0 if self.specular else self.prob.lit(R)


def _robust_profile(work, n, It, W0, V, floor, *, rounds):
    """Residuals (M, K) after ``rounds`` of IRLS from the weights ``W0`` (robust profiles)."""
    import torch

    W = W0
    s = torch.full((n.shape[0],), float("nan"), dtype=n.dtype, device=n.device)
    for k in range(rounds):
        n, s, R, _ = work.prob.solve(n, s, It, max_iter=15, W=W, V=V)
        r = work.prediction(s, R) - It
        if k < rounds - 1:
            with torch.no_grad():
                W = _reweight(r, work.lit(R) | (It > floor[:, None]), floor, None)
    return r, n


def fit_model(I3, L, n0, ok, model, *, fit, device, dtype, max_iter, callback, robust=False,
              inliers=None, views=None) -> ModelFit:
    """Model-based refinement from the robust estimate ``n0`` on the pixels ``ok``.

    ``robust``: iteratively reweighted least squares (``_ROUNDS`` rounds of Levenberg-Marquardt
    with Tukey's biweight on the model's residuals, scaled per pixel by their MAD), started
    from ``inliers`` (K, M), the Lambertian robust method's; cast shadows and highlights the
    model does not explain are down-weighted, and dark observations
    (:func:`bright_observations`) left out.
    ``views`` (M, 3): each pixel's direction toward the viewer (perspective; default
    orthographic). A model with a specular lobe (:mod:`sfs._ps_specular`) gets per-pixel
    diffuse and specular weights (``ModelFit.specular``).
    """
    import torch

    dt = torch.float64 if dtype is None else dtype
    dev = torch.device("cpu") if device is None else torch.device(device)
    I = I3 if I3.ndim == 2 else I3.mean(axis=-1)  # (K, M) grey: the normal is shared
    _check_fit(model, fit)
    specular = split_specular(model) is not None

    It = torch.as_tensor(I.T, dtype=dt, device=dev)  # (M, K)
    V = None if views is None else torch.as_tensor(views, dtype=dt, device=dev)
    n_init = torch.as_tensor(np.where(ok[:, None], n0, [0.0, 0.0, 1.0]), dtype=dt, device=dev)
    n_init = n_init / n_init.norm(dim=1, keepdim=True)
    s_nan = torch.full((n_init.shape[0],), float("nan"), dtype=dt, device=dev)
    W = W_all = bright = None
    if robust:
        W_all = torch.as_tensor((np.ones(I.shape, bool) if inliers is None else inliers).T,
                                dtype=dt, device=dev)
        bright = torch.as_tensor(bright_observations(I).T, dtype=dt, device=dev)
        W = _redundant(bright * W_all)
        W_all = _redundant(W_all)
    floor = 1e-6 * It.abs().amax(dim=1).clamp_min(torch.finfo(dt).tiny)
    history: list = []
    params: dict = {}
    at_bound: list = []
    if fit:
        idx = np.flatnonzero(ok)
        idx = idx[np.linspace(0, idx.size - 1, min(_SUBSET, idx.size)).astype(int)]
        sub = torch.as_tensor(idx, device=dev)
        Vs = None if V is None else V[sub]
        # The profiles keep the dim observations: grazing light is where n shows (leaving them
        # out took a cat rendered with n = 1.5, roughness 0.2 to n = 2.6, roughness 0.41).
        Ws = None if W_all is None else W_all[sub]
        ns = n_init[sub]
        if specular and robust:
            # The lobe explains highlights that the Lambertian inliers drop: the trials use the
            # weights (and start from the normals) of the starting parameters' robust fit, fixed
            # so that their weighted costs are comparable.
            r, ns = _robust_profile(_Working(model, L, dt, dev), ns, It[sub], Ws, Vs,
                                    floor[sub], rounds=2)
            with torch.no_grad():
                seen = (r + It[sub] > 0) | (It[sub] > floor[sub][:, None])
                Ws = _reweight(r, seen, floor[sub], None)
        sweeps = 2 if specular and len(fit) > 1 else 1
        for k, name in enumerate(fit * sweeps):
            def profiled(v, name=name, base=model):
                work = _Working(_with(base, **{name: float(v)}), L, dt, dev)
                *_, cost = work.prob.solve(ns, s_nan[sub], It[sub], max_iter=15, W=Ws, V=Vs)
                return float(cost.sum())

            lo, hi = _BOUNDS[name]
            if k >= len(fit):  # the second sweep refines about the first one's value
                w = 0.1 * (hi - lo)
                lo, hi = max(lo, params[name] - w), min(hi, params[name] + w)
            res = minimize_scalar(profiled, bounds=(lo, hi), method="bounded",
                                  options={"xatol": _XATOL_SPECULAR if specular else _XATOL,
                                           "maxiter": max_iter})
            model = _with(model, **{name: float(res.x)})
            params[name] = float(res.x)
            log.info("fit %s = %.5f (profiled cost %.3g)", name, res.x, res.fun)
        for name in params:
            lo, hi = _BOUNDS[name]
            v = params[name]
            tol = 10 * (_XATOL_SPECULAR if specular else _XATOL)
            bound = lo if v - lo <= tol else hi if hi - v <= tol else None
            if bound is not None:
                at_bound.append(name)
                warnings.warn(f"fit: {name} = {v:.4g} ran to its search bound {bound:g}: the "
                              "images do not determine it (see PSResult.at_bound)",
                              RuntimeWarning, stacklevel=4)
    work = _Working(model, L, dt, dev)
    prob = work.prob
    n, s = n_init, s_nan
    for k in range(_ROUNDS if robust else 1):
        n, s, R, _ = prob.solve(n, s, It, max_iter=max_iter, callback=callback,
                                history=history, W=W, V=V)
        if not robust or prob.stopped:
            break
        with torch.no_grad():
            if k == _ROUNDS - 1:
                n, s, R = _restart(work, n, s, R, It, V, floor, bright, max_iter)
            W = _reweight(work.prediction(s, R) - It, work.lit(R) | (It > floor[:, None]),
                          floor, bright)
    n_np = n.detach().cpu().numpy()
    s_np = s.detach().cpu().numpy()
    spec = None
    if specular:
        a_np, spec = s_np[:, 0], s_np[:, 1]
        ok_out = np.isfinite(n_np).all(1) & np.isfinite(s_np).all(1) & (s_np.sum(1) > 0)
    else:
        a_np = s_np
        ok_out = np.isfinite(n_np).all(1) & np.isfinite(s_np) & (s_np > 0)
    if I3.ndim == 3 and isinstance(prob, _QuadraticProblem):  # nonlinear in each albedo
        Rq = R.detach().cpu().numpy()
        alb = quadratic_albedo_per_channel(Rq[..., 0].T, Rq[..., 1].T, I3, a_np)
    elif I3.ndim == 3:  # per-channel albedo: each channel scaled on the fitted shading
        if specular:
            Rd, Rs = (x.detach().cpu().numpy().T for x in prob.bases(n, V))
            I3 = I3 - (s_np[:, 1] * Rs)[..., None]
            Rn = Rd
        else:
            Rn = R.detach().cpu().numpy().T  # (K, M)
        den = (Rn * Rn).sum(0)
        alb = np.einsum("km,kmc->mc", Rn, I3) / np.where(den > 0, den, 1)[:, None] * work.d_scale
    else:
        alb = a_np * work.d_scale
    inl = np.ones(I.shape, bool) if W is None else (W > 0).cpu().numpy().T
    return ModelFit(normals=n_np, albedo=alb, ok=ok_out, model=model, params=params,
                    history=history, inliers=inl, stopped=prob.stopped,
                    at_bound=tuple(at_bound), specular=spec)
