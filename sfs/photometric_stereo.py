r"""Calibrated photometric stereo for any reflectance model.

``photometric_stereo(images, lights, mask, *, model, method)`` recovers unit normals and albedo
from K >= 3 images under known distant lights. Image values are radiance per unit irradiance in
the library's scale (:mod:`reflectance.conventions`): a Lambertian pixel is
:math:`(\rho/\pi)\max(0, n\cdot l)`, and the returned ``albedo`` is :math:`\rho`; for another model
it is the per-pixel factor ``s`` in ``image = s * model.radiance(n, l)`` times the model's own
``albedo`` (or ``rho`` for Wolff's constant and shape modes; ``s`` itself in Wolff's geometric
mode, whose radiance has no albedo factor). Full Oren-Nayar (``sigma > 0``), whose
interreflection term is quadratic in the albedo, gets each pixel's albedo as the model's own:
``image = model(albedo=a).radiance(n, l)``.

Methods (``PS_METHODS``):

* ``"lstsq"``: Woodham (1980): one pseudo-inverse of the light matrix applied to every pixel.
* ``"robust"``: per pixel, drop the darkest and brightest intensities (shadows, highlights),
  then iteratively reweighted least squares with Tukey's biweight on MAD-scaled residuals and
  rejection of lights the estimate puts in attached shadow; reports the inliers.
* ``"l1"``: least absolute residuals (the sparse-error model of Ikehata et al. 2012 with
  the error's L1 norm, solved per pixel by IRLS, batched).
* ``"model"``: per-pixel nonlinear least squares on ``s * model.radiance(n, l)`` by
  Levenberg-Marquardt in torch (forward-mode Jacobians), started from ``"robust"``; optionally
  with material parameters shared by the object (``fit=("n",)`` for Wolff, ``("sigma",)`` for
  Oren-Nayar).

What every method stands behind:

* Conditioning: the (K, 3) matrix of unit light directions must have a condition number
  (largest over smallest singular value) of at most ``LIGHT_CONDITION_LIMIT``; nearly coplanar
  or collinear lights are refused (``ValueError`` naming ``lights``), since image noise is
  amplified by up to that factor in the normals. The robust methods solve each pixel from a
  subset of the lights (its inliers, ``PSResult.inliers``); a pixel whose inlier lights exceed
  the same limit is flagged (``valid`` False). ``PSResult.light_condition`` reports the light
  matrix's condition number.
* Orientation: a pixel whose normal faces away from the viewer (``n_z <= 0``, orthographic) is
  not valid, nor (robust, l1, model) one whose intensities sum to no positive radiance; lstsq's
  normal of such a pixel faces away for lights about the view. Negative values are allowed
  (noise after a dark-frame subtraction), but a stack with no positive value inside the mask is
  refused.
* Channels: ``(K, H, W, 4)`` is read as RGBA: the alpha channel is dropped (it is no colour;
  pass it as ``mask`` if it marks the object), as :func:`sfs.read_folder` does.
* Range: finite images of any magnitude work: values whose squares would leave the floating-point
  range are scaled by a power of two first (exact), and the albedo and residual scaled back.
* Memory: the robust and L1 solvers and the residual run over blocks of pixels, so their
  temporaries stay a bounded size whatever the image size (the results do not depend on it).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from reflectance import Lambert, get_model
from reflectance._base import ReflectanceModel
from reflectance._validation import check_intrinsics

from ._checks import check_torch
from ._contract import (
    STOPPED,
    SolverResult,
    call_custom,
    given_arguments,
    warn_ignored,
    wrap_callback,
)
from ._ps_inputs import (
    LIGHT_CONDITION_LIMIT,
    Pixels,
    check_options,
    masked_stack,
    prepare_images,
    prepare_lights,
    scan,
)
from ._ps_lambert import (
    combine_channels,
    conditioned,
    l1_lambert,
    lstsq_full,
    lstsq_grey_checked,
    normals_albedo,
    robust_lambert,
)
from ._ps_specular import pixel_views, split_specular

__all__ = ["photometric_stereo", "PSResult", "PS_METHODS", "LIGHT_CONDITION_LIMIT"]

log = logging.getLogger(__name__)

PS_METHODS = ("lstsq", "robust", "l1", "model")


@dataclass
class PSResult(SolverResult):
    """What :func:`photometric_stereo` returns (with the fields of :class:`SolverResult`).

    Attributes
    ----------
    normals : (H, W, 3)
        Unit normals (camera frame); zero outside the mask and at degenerate pixels.
    albedo : (H, W) or (H, W, C)
        Albedo in the model's radiance scale (Lambert: rho); 0 where not estimated.
    residual : (H, W)
        RMS over the lights of the fit residual (inliers only for robust methods); NaN outside
        the mask. Computed on first use.
    residual_rms : float
        RMS of ``residual`` over the valid pixels.
    inliers : (K, H, W) bool or None
        Lights used per pixel (robust methods).
    valid : (H, W) bool
        Pixels with an estimate the solver stands behind: lit by enough lights whose condition
        number is at most ``LIGHT_CONDITION_LIMIT``, normal facing the viewer (``n_z > 0``) and
        positive radiance.
    model : dict
        The model that was fitted (``ReflectanceModel.to_dict``), fitted parameters included.
    params : dict
        Material parameters fitted with ``fit=`` (empty otherwise).
    at_bound : tuple of str
        The fitted parameters that ran to their search bound: the images do not determine
        them, and a ``RuntimeWarning`` said so.
    specular : (H, W) or None
        Per-pixel specular weight (>= 0) of a model with a specular lobe (``"wolff-ggx"``, a
        :class:`reflectance.Dichromatic`) fitted by ``"model"``: the image is
        ``albedo``-scaled diffuse radiance plus ``specular`` times the lobe at unit weight;
        NaN outside ``valid``. None for the other models and methods.
    light_intensities : (K,) or None
        The per-light intensities estimated with ``intensities="estimate"`` (relative, mean
        1; the images were divided by them), None otherwise.
    ambient : (K,) or (K, C) or None
        The per-image offsets estimated with ``ambient="estimate"`` (in the units of the
        images after any ``intensities`` were divided out; the fit is of the images less
        them), None otherwise.
    history : list of float
        Cost per iteration (iterative methods).
    timings : dict
        Seconds per stage (``prepare``, ``init``, ``solve``, ``total``; with
        ``ambient="estimate"`` the last solve's, ``ambient`` and ``total`` the whole loop's);
        ``time`` is the total.
    light_condition : float
        Condition number of the (K, 3) matrix of unit light directions (largest over smallest
        singular value; at most ``LIGHT_CONDITION_LIMIT``). NaN when a custom method does not
        set it.
    """

    normals: np.ndarray
    albedo: np.ndarray
    residual_fn: Callable[[], np.ndarray] = field(repr=False)
    inliers: np.ndarray | None
    valid: np.ndarray
    model: dict
    params: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    light_condition: float = float("nan")
    at_bound: tuple = ()
    specular: np.ndarray | None = None
    light_intensities: np.ndarray | None = None
    ambient: np.ndarray | None = None
    _residual: np.ndarray | None = field(default=None, repr=False)

    @property
    def residual(self) -> np.ndarray:
        """RMS residual per pixel (computed on first use: it costs a pass over the images)."""
        if self._residual is None:
            self._residual = self.residual_fn()
        return self._residual

    @property
    def residual_rms(self) -> float:
        """RMS of the per-pixel residual over the valid pixels (NaN if there are none)."""
        r = self.residual[self.valid]
        r = r[np.isfinite(r)]
        return float(np.sqrt(np.mean(r * r))) if r.size else float("nan")


# Arguments of the front door that each method uses (the others warn when given).
_USES = {
    "lstsq": frozenset({"model", "intensities"}),
    "robust": frozenset({"model", "intensities", "max_iter", "trim", "callback"}),
    "l1": frozenset({"model", "intensities", "max_iter", "callback"}),
    "model": frozenset({"model", "intensities", "fit", "device", "dtype", "max_iter", "trim",
                        "robust", "callback", "K"}),
}


# --------------------------------------------------------------------------- front door
def photometric_stereo(images: Any, lights: Any, mask: Any = None, *,
                       model: str | ReflectanceModel = "lambert", method: str | Callable | None
                       = None, intensities: Any = None, fit: tuple[str, ...] = (),
                       device: Any = None, dtype: Any = None, max_iter: int | None = None,
                       trim: tuple[float, float] = (0.25, 0.1), robust: bool = True,
                       K: Any = None, ambient: str | None = None,
                       callback: Callable | None = None) -> PSResult:
    """Normals and albedo from ``K`` images under known distant lights.

    Parameters
    ----------
    images : array_like (K, H, W) or (K, H, W, C)
        Float radiance, or 8/16-bit integers (scaled to [0, 1]); NumPy arrays or torch tensors
        (detached, copied to the CPU). ``C = 4`` is RGBA: the alpha channel is dropped. Finite
        inside the mask, with some positive value there; any magnitude (see the module notes).
    lights : array_like (K, 3)
        Directions toward the lights (normalised here), camera frame of
        :mod:`reflectance.conventions`; their condition number must be at most
        ``LIGHT_CONDITION_LIMIT``.
    mask : array_like (H, W) bool, optional
        Pixels to solve (default all).
    model : str or ReflectanceModel
        Any model of :mod:`reflectance` (a name takes its defaults).
    method : {"lstsq", "robust", "l1", "model"} or callable, optional
        Default ``"lstsq"`` for Lambert, ``"model"`` otherwise. A callable is called as
        ``method(images, lights, mask, **options)`` with every other argument of this function
        (those it names, or all with ``**kwargs``; ``model`` as a model instance) and must
        return a :class:`PSResult`. An argument the chosen method does not use warns
        (``RuntimeWarning``).
    intensities : array_like (K,) or (K, C), or "estimate", optional
        Per-light (per-channel) intensities, divided out of the images. ``"estimate"``:
        semi-calibrated photometric stereo, the directions known and the intensities not: they
        are estimated first (:func:`sfs.uncalibrated.estimate_intensities`, relative, mean 1;
        at least 5 images), divided out, and reported in ``light_intensities``.
    fit : tuple of str, str or None
        Material parameters to estimate jointly (``"model"`` only), shared by the object;
        distinct names (a string is one name, None none).
    robust : bool
        ``"model"``: iteratively reweighted least squares with Tukey's biweight on the model's
        residuals (scaled per pixel by their MAD), started from the robust method's inliers,
        so that cast shadows and highlights the model does not describe are down-weighted;
        observations darker than a tenth of their pixel's 90th-percentile brightness (possible
        shadows) are left out (``inliers`` reports the observations kept). False fits every
        observation.
    K : array_like (3, 3), optional
        Camera intrinsics (OpenCV: ``[u, v, 1] ~ K [x, y_down, z_forward]``, u the column and v
        the row, pixel centres at integers) of a perspective camera: ``"model"`` gives every
        pixel its own direction toward the viewer (the models' radiance depends on it). Default
        orthographic (view ``(0, 0, 1)``). Lambertian fits ignore it (``RuntimeWarning``).
    ambient : {None, "estimate"}
        ``"estimate"``: each image carries an additive offset of its own (room light, stray
        light, a black level), read where the fitted normals put pixels in attached shadow
        (the mean of the middle half over pixels with ``n . l < -0.1``, rim pixels left out;
        an image without 20 such pixels gets the others' median) and subtracted, the images
        solved again (twice; any method, about three times the time); reported in
        ``ambient``. ``intensities`` are divided out first (and
        ``"estimate"`` estimates them from the images as given); a callable ``method`` then
        receives float images, already divided, with ``intensities=None``. Default None.
    device : str or torch.device, optional
        Where ``"model"`` computes (default CPU); a device this torch build or machine
        does not have, and ``"meta"`` (no data), are refused.
    dtype : torch.dtype, optional
        ``torch.float32`` or ``torch.float64`` (default) for ``"model"``.
    max_iter : int >= 0, optional
        Iterations of the iterative methods (robust 10, l1 30, model 40).
    trim : (low, high)
        Fractions (>= 0, ``low + high < 1``) of the darkest and brightest intensities that
        ``"robust"`` (and the start of ``"model"``) drops at first.
    callback : callable, optional
        ``callback(intermediate_result)`` after each iteration of ``"robust"``, ``"l1"`` and
        ``"model"``, with an :class:`sfs.IntermediateResult`; raising ``StopIteration`` stops
        the solver (the result then has ``success=False``). The old form
        ``callback(iteration, cost)`` still works and warns (``DeprecationWarning``).

    Returns
    -------
    PSResult
        Pixels the solver cannot stand behind (too few lit lights, ill-conditioned lit lights,
        a normal facing away, no positive radiance) are flagged in ``valid``, with zero normals
        and albedo.

    Raises
    ------
    ValueError
        Naming the parameter: fewer than 3 images, lights with a condition number above
        ``LIGHT_CONDITION_LIMIT`` (coplanar, nearly coplanar or collinear), shape mismatches,
        NaN or infinity inside the mask, no positive image value inside the mask, an empty
        mask, an unknown method, ``trim``, ``max_iter``, ``device``, ``dtype`` or ``K`` out of
        range, or parameters that the model does not have (or that ``fit`` cannot estimate).
    """
    t0 = time.perf_counter()
    options = dict(model=model, intensities=intensities, fit=fit, device=device, dtype=dtype,
                   max_iter=max_iter, trim=trim, robust=robust, K=K, ambient=ambient,
                   callback=callback)
    mdl = get_model(model)
    if ambient is not None:
        return _ambient_loop(images, lights, mask, method, ambient, options)
    if method is None:
        method = "lstsq" if isinstance(mdl, Lambert) else "model"
    if callable(method):
        return call_custom(method, dict(images=images, lights=lights, mask=mask),
                           {**options, "model": mdl}, PSResult, "photometric_stereo")
    if method not in PS_METHODS:
        raise ValueError(f"method must be one of {PS_METHODS} or a callable, got {method!r}")
    fit = _fit_names(fit)
    if fit and method != "model":
        raise ValueError(f"fit= needs method='model', got method={method!r}")
    fields = {f.name for f in dataclasses.fields(mdl)}
    for name in fit:
        if name not in fields:
            raise ValueError(f"fit: model {mdl.name!r} has no parameter {name!r} "
                             f"(it has {', '.join(sorted(fields))})")
    given = given_arguments(photometric_stereo, options)
    used = _USES[method] - ({"K"} if isinstance(mdl, Lambert) else set())
    warn_ignored(method, given, used, "photometric_stereo")
    if K is not None and "K" in used:
        K = check_intrinsics(K, "K")
    else:
        K = None
    trim, max_iter = check_options(trim, max_iter, method)
    if method == "model" and (device is not None or dtype is not None):
        device, dtype = check_torch(device, dtype)
    cb = wrap_callback(callback, lambda r: (r.iteration - 1, r.energy), 2, "photometric_stereo")
    intensities, estimated = _given_intensities(intensities, images, lights, mask)
    imgs, m = prepare_images(images, mask, intensities)
    L, cond = prepare_lights(lights, imgs.shape[0])
    timings = {"prepare": time.perf_counter() - t0}
    h, w = m.shape
    history: list = []
    inliers = None
    params: dict = {}
    nit = 0
    stopped = False
    at_bound: tuple = ()
    spec = None
    views = None if K is None else pixel_views(K, m)
    t1 = time.perf_counter()
    if method == "lstsq" and imgs.ndim == 3 and m.mean() > 0.5:
        normals, albedo, valid, scale = lstsq_grey_checked(imgs, L, m)
        timings["solve"] = time.perf_counter() - t1
        timings["total"] = time.perf_counter() - t0
        return _result(imgs, L, m, normals, albedo, valid, None, mdl, method, params, 0,
                       history, timings, False, cond, scale, intensities=estimated)
    # Values are checked (finite, some positive, magnitude) before any arithmetic on them.
    scale, positive = scan(imgs, m, imgs.dtype if method == "lstsq" else np.float64)
    if method == "lstsq":
        work = imgs if scale == 1.0 else imgs.astype(np.float64) * scale
        n, alb, ok = combine_channels(lstsq_full(work, L, m))
        del work
    else:
        its = max_iter
        if method == "model":  # the model fit needs every pixel at once
            src = Pixels(masked_stack(imgs, m).astype(np.float64) * scale, None)
        else:
            src = Pixels(imgs, m, scale)
        if method == "robust" or method == "model":
            b, ok, W, basis, stopped = robust_lambert(
                src, L, low=trim[0], high=trim[1],
                iterations=10 if its is None or method == "model" else its, history=history,
                callback=cb if method == "robust" else None)
        else:
            b, ok, W, basis, stopped = l1_lambert(src, L, iterations=30 if its is None else its,
                                           history=history, callback=cb)
        n, alb, ok2 = normals_albedo(src, b, L, W)
        ok &= ok2 & conditioned(L, basis)
        del b, basis
        inliers = W
        nit = len(history)
        if method == "model" and (not isinstance(mdl, Lambert) or fit):
            from ._ps_model import fit_model

            timings["init"] = time.perf_counter() - t1
            t1 = time.perf_counter()
            if not isinstance(robust, (bool, np.bool_)):
                raise ValueError(f"robust must be True or False, got {robust!r}")
            res = fit_model(src.flat, L, n, ok, mdl, fit=fit, device=device, dtype=dtype,
                            robust=bool(robust), inliers=W, views=views,
                            max_iter=40 if its is None else its, callback=cb)
            n, alb, mdl, params = res.normals, res.albedo, res.model, res.params
            ok &= res.ok
            history = res.history
            nit = len(res.history)
            inliers = res.inliers
            stopped = res.stopped
            at_bound = res.at_bound
            spec = res.specular
        del src
    # Facing away from the viewer, or no positive radiance: not an estimate to stand behind.
    ok &= (n[:, 2] if views is None else np.sum(n * views, axis=1)) > 0
    if method != "lstsq":  # lstsq's fast path does not sum the images (see the module notes)
        ok &= positive
    if scale != 1.0:
        alb = alb / scale
    timings["solve"] = time.perf_counter() - t1

    normals = np.zeros((h, w, 3))
    normals[m] = np.where(ok[:, None], n, 0.0)
    alb_shape = (h, w) + alb.shape[1:]
    albedo = np.zeros(alb_shape)
    albedo[m] = np.where(ok.reshape((-1,) + (1,) * (alb.ndim - 1)), alb, 0.0)
    valid = np.zeros((h, w), bool)
    valid[m] = ok
    inl_full = None
    if inliers is not None:
        inl_full = np.zeros((imgs.shape[0], h, w), bool)
        inl_full[:, m] = inliers
    spec_full = None
    if spec is not None:
        spec_full = np.full((h, w), np.nan)
        spec_full[m] = np.where(ok, spec / scale, np.nan)
    del n, alb, inliers
    timings["total"] = time.perf_counter() - t0
    return _result(imgs, L, m, normals, albedo, valid, inl_full, mdl, method, params, nit,
                   history, timings, stopped, cond, scale, at_bound, spec_full, views,
                   estimated)


def _given_intensities(intensities, images, lights, mask):
    """``(intensities, estimated)`` for the ``intensities`` argument.

    ``"estimate"`` is estimated from the images (semi-calibrated; ``estimated`` is then the
    same array); anything else passes as given, with ``estimated`` None.
    """
    if not isinstance(intensities, str):
        return intensities, None
    if intensities != "estimate":
        raise ValueError(f"intensities must be an array or 'estimate', got {intensities!r}")
    from ._uncalibrated.semi import estimate_intensities  # sfs.uncalibrated imports this

    estimated = estimate_intensities(images, lights, mask)
    return estimated, estimated


def _ambient_loop(images, lights, mask, method, ambient, options) -> PSResult:
    """``photometric_stereo`` with per-image ambient offsets estimated (:mod:`sfs._ps_ambient`)."""
    from ._ps_ambient import check_ambient, solve_with_ambient

    t0 = time.perf_counter()
    check_ambient(ambient)
    intensities, estimated = _given_intensities(options["intensities"], images, lights, mask)
    imgs, m = prepare_images(images, mask, intensities)
    L, _ = prepare_lights(lights, imgs.shape[0])
    rest = {**options, "intensities": None, "ambient": None}

    def solve(x):
        return photometric_stereo(x, lights, m, method=method, **rest)

    res = solve_with_ambient(solve, imgs, m, L, t0)
    if estimated is not None:
        res.light_intensities = estimated
    return res


def _fit_names(fit) -> tuple:
    """``fit`` as a tuple of distinct parameter names (one string is one name; None is none)."""
    if fit is None:
        return ()
    if isinstance(fit, str):
        return (fit,)
    try:
        names = tuple(fit)
    except TypeError:
        raise ValueError(f"fit must be a tuple of parameter names, got {fit!r}") from None
    for name in names:
        if not isinstance(name, str):
            raise ValueError(f"fit must be a tuple of parameter names, got {name!r} in it")
        if names.count(name) > 1:
            raise ValueError(f"fit: {name!r} is given more than once")
    return names


def _residual(imgs, L, m, normals, albedo, inl_full, final_model, scale, spec=None,
              views=None) -> np.ndarray:
    """RMS residual per pixel over the lights (the inliers where given), block by block."""
    h, w = m.shape
    src = Pixels(imgs, m, scale)
    nflat = normals.reshape(-1, 3)
    aflat = albedo.reshape((h * w,) + albedo.shape[2:])
    inl_flat = None if inl_full is None else inl_full.reshape(inl_full.shape[0], -1)
    out = np.full(h * w, np.nan)
    parts = split_specular(final_model) if spec is not None else None
    vflat = None
    if views is not None:
        vflat = np.zeros((h * w, 3))
        vflat[m.ravel()] = views
    sflat = None if spec is None else spec.ravel()
    lambert = isinstance(final_model, Lambert)
    if not lambert:
        from ._ps_model import pixel_radiance  # the albedo's meaning under the fitted model
    for s in src.blocks:
        at = src.where(s)
        I = src.grey(s)
        nn = nflat[at]
        a = aflat[at] if albedo.ndim == 2 else aflat[at].mean(axis=-1)
        if scale != 1.0:
            a = a * scale
        v = (0.0, 0.0, 1.0) if vflat is None else vflat[at]
        if parts is not None:
            b = np.nan_to_num(sflat[at]) * scale
            pred = parts[0].radiance(nn, L, v) * a + parts[1].radiance(nn, L, v) * b
        elif lambert:
            pred = a / np.pi * np.maximum(L @ nn.T, 0)
        else:
            pred = pixel_radiance(final_model, nn, L, v, a)
        r = I - pred
        if inl_flat is None:
            sq = r * r
            cnt = np.full(sq.shape[1], sq.shape[0])
        else:
            inl = inl_flat[:, at]
            sq = np.where(inl, r * r, 0.0)
            cnt = inl.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):  # no inlier: NaN
            out[at] = np.sqrt(sq.sum(axis=0) / cnt)
    if scale != 1.0:
        out /= scale
    return out.reshape(h, w)


def _result(imgs, L, m, normals, albedo, valid, inl_full, final_model, method, params, nit,
            history, timings, stopped, cond, scale, at_bound=(), spec=None,
            views=None, intensities=None) -> PSResult:
    def residual_fn():
        return _residual(imgs, L, m, normals, albedo, inl_full, final_model, scale, spec, views)

    n_ok = int(valid.sum())
    n_bad = int(m.sum()) - n_ok
    msg = f"{method}: {n_ok} pixels solved" + (f", {n_bad} degenerate (flagged in valid)"
                                               if n_bad else "")
    if at_bound:
        msg += f"; {', '.join(at_bound)} at the search bound (not determined by the images)"
    if stopped:
        msg += f"; {STOPPED}"
    return PSResult(normals=normals, albedo=albedo, residual_fn=residual_fn, inliers=inl_full,
                    valid=valid, success=n_ok > 0 and not stopped, message=msg, method=method,
                    model=final_model.to_dict(), params=params, iterations=nit,
                    history=history, timings=timings, time=timings["total"],
                    light_condition=cond, at_bound=tuple(at_bound), specular=spec,
                    light_intensities=intensities)
