"""The ``ps`` suite: photometric stereo, scenes x models x noise x methods.

* Synthetic: analytic scenes (sphere, vase, peaks) rendered with Lambert, Wolff (n = 1.5,
  p = 0.95) and Oren-Nayar (sigma = 0.3) under a hemisphere of lights, noise-free and with 1%
  noise; methods lstsq, robust, l1 and the model-based solver with the true model.
* With the real data (``$SFS_DATA`` or ``../shared/data``; full preset): the DiLiGenT ball's
  photographs with every linear method, and DiLiGenT ground-truth normal maps rendered under the
  ball's 96 lights (``benchmarks/bench_ps.py`` runs the same cases and adds the speed check).

Mean angular error of the normals over the valid mask, degrees.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import reflectance

from . import Suite, doc_title
from ._meta import find_data
from .runner import Case

#: name -> (model name, parameters): the models scenes are rendered with.
MODELS: dict[str, tuple[str, dict[str, Any]]] = {
    "lambert": ("lambert", {}),
    "wolff": ("wolff", {"n": 1.5, "p": 0.95}),
    "oren-nayar": ("oren-nayar", {"sigma": 0.3}),
}
LINEAR = ("lstsq", "robust", "l1")
OBJECTS = ("ball", "bear", "buddha", "cat", "cow", "goblet", "harvest", "pot1", "pot2", "reading")
_NOISE_KEYS = ("scene", "size", "object", "stride", "model", "noise", "lights")


def _model(params):
    name, mparams = MODELS[params["model"]]
    return reflectance.get_model(name, **mparams)


def _solve(images, lights, mask, truth, model, method, arrays, **options) -> dict[str, Any]:
    from sfs import angular_error, error_summary, photometric_stereo

    r = photometric_stereo(images, lights, mask, model=model if method == "model" else "lambert",
                           method=method, **options)
    ok = mask & r.valid
    out = {"pixels": int(mask.sum()), "valid": int(ok.sum()), "time_s": r.timings.get("total"),
           "success": r.success, **error_summary(r.normals, truth, mask)}
    if r.params:
        out["params"] = r.params
    if arrays:
        out["_arrays"] = {"normals": np.where(ok[..., None], r.normals, np.nan),
                          "angular_error_deg": angular_error(r.normals, truth, ok)}
    return out


def synthetic(params, rng, arrays) -> dict[str, Any]:
    """An analytic scene rendered with a model under a hemisphere of lights, then solved."""
    import datasets_synth as ds

    size = params["size"]
    scene = ds.get_scene(params["scene"], shape=(size, size))
    lights = ds.hemisphere(params["lights"])
    model = _model(params)
    b = ds.render(scene, model, lights, noise=params["noise"] or None, rng=rng)
    # the solvers see the pixels the silhouette does not cross (full coverage)
    mask = b.mask & (b.coverage >= 1) if b.coverage is not None else b.mask
    return _solve(b.images, lights.directions, mask, b.normals, model, params["method"], arrays)


def diligent_rendered(params, rng, arrays) -> dict[str, Any]:
    """A DiLiGenT ground-truth normal map rendered under the ball's 96 lights, then solved."""
    import datasets_synth as ds
    from sfs import read_diligent

    data = find_data()
    st = params["stride"]
    d = np.load(data / "diligent_normals" / f"{params['object']}.npz")
    n = d["normal"][::st, ::st].astype(np.float64)
    m = d["mask"][::st, ::st] > 0
    L = read_diligent(data / "diligent_native" / "ballPNG", color="gray").light_directions
    model = _model(params)
    b = ds.render(ds.from_normals(n, m), model, L, noise=params["noise"] or None, rng=rng)
    return _solve(b.images, L, m, n, model, params["method"], arrays)


def real_model_options(K) -> dict[str, Any]:
    """The physical model's settings for every real capture.

    Wolff + GGX with n and roughness fitted, each image's ambient offset estimated, the
    camera's intrinsics ``K``.
    """
    return {"model": reflectance.WolffGGX(n=1.5, roughness=0.3), "fit": ("n", "roughness"),
            "ambient": "estimate", "K": K}


def diligent_ball(params, rng, arrays) -> dict[str, Any]:
    """The DiLiGenT ball's 96 photographs.

    The model row uses :func:`real_model_options` under DiLiGenT's one camera.
    """
    from sfs import read_diligent

    data = find_data()
    ball = read_diligent(data / "diligent_native" / "ballPNG", color="gray")
    if params["method"] != "model":
        return _solve(ball.images, ball.light_directions, ball.mask, ball.normals, "lambert",
                      params["method"], arrays)
    opts = real_model_options(np.load(data / "diligent_normals" / "cat.npz")["K"])
    return _solve(ball.images, ball.light_directions, ball.mask, ball.normals, opts.pop("model"),
                  "model", arrays, **opts)


def _methods(model: str) -> tuple[str, ...]:
    return LINEAR + (() if model == "lambert" else ("model",))


def real_cases(objects=("ball", "cat", "pot1"), stride: int = 1, noise=(0.0, 0.01)) -> list[Case]:
    """The real-data cases of ``benchmarks/bench_ps.py``.

    The ball's photographs, and DiLiGenT normal maps rendered with each model.
    """
    cases = []
    for obj in objects:
        if obj not in OBJECTS:
            raise ValueError(f"unknown DiLiGenT object {obj!r}; available: {', '.join(OBJECTS)}")
        if obj == "ball":
            cases += [Case(f"ball (real)/{m}", diligent_ball, {"object": "ball", "method": m})
                      for m in LINEAR + ("model",)]
            continue
        for model in MODELS:
            for nz in noise:
                for method in _methods(model):
                    cases.append(Case(f"diligent/{obj}/{model}/noise={nz:g}/{method}",
                                      diligent_rendered,
                                      {"object": obj, "stride": stride, "model": model,
                                       "model_params": MODELS[model][1], "noise": nz,
                                       "method": method}, rng_keys=_NOISE_KEYS))
    return cases


def cases(preset: str) -> list[Case]:
    """The synthetic cases of ``preset`` ("full", "quick" or "tiny")."""
    if preset == "tiny":
        scenes, size, models, noise, nl = ("sphere",), 32, ("lambert", "wolff"), (0.01,), 12
    elif preset == "quick":
        scenes, size, models, noise, nl = ("sphere", "vase", "peaks"), 96, tuple(MODELS), \
            (0.0, 0.01), 24
    else:
        scenes, size, models, noise, nl = ("sphere", "vase", "peaks"), 160, tuple(MODELS), \
            (0.0, 0.01), 24
    cases = []
    for scene in scenes:
        for model in models:
            for nz in noise:
                methods = _methods(model) if preset != "tiny" else \
                    ("lstsq",) + (("model",) if model != "lambert" else ())
                for method in methods:
                    cases.append(Case(f"{scene}/{model}/noise={nz:g}/{method}", synthetic,
                                      {"scene": scene, "size": size, "lights": nl,
                                       "model": model, "model_params": MODELS[model][1],
                                       "noise": nz, "method": method}, rng_keys=_NOISE_KEYS))
    return cases


SUITE = Suite(
    name="ps", description=doc_title(__doc__), cases=cases, real_cases=real_cases,
    real_what="DiLiGenT",
    columns=(("case", "name", ""), ("pixels", "valid", "d"),
             ("mean (deg)", "mean_angular_error_deg", ".3f"),
             ("median (deg)", "median_angular_error_deg", ".3f"), ("time (s)", "time_s", ".2f")))
