"""Radiance and its derivatives along the normal's tangent plane, evaluated in pixel blocks.

The per-pixel Levenberg-Marquardt of :mod:`sfs._ps_model` and :mod:`sfs._ps_specular` needs, at
every step, the radiance of M pixels under K lights and its derivative along two tangents of each
normal. Both are evaluated over blocks of pixels small enough (``_BLOCK_ELEMENTS`` values per
(block, K) tensor) for the intermediate tensors to stay in the processor's cache: a whole
44k x 96 image's temporaries are 34 MB each, and such sizes ran 2-7x slower per value (measured
in ``benchmarks/bench_ps.py --models``). The derivatives are forward differences of the model's
own radiance, so any model of :mod:`reflectance` works.
"""

from __future__ import annotations

_BLOCK_ELEMENTS = 1 << 18  # values per (pixels, lights) block: about 2 MB in float64
_MIN_BLOCK = 64  # pixels
# Radians (and relative, for a scale): a Levenberg-Marquardt step this small has converged,
# below the rounding floor of most data (a rejected step there would only raise lambda).
STEP_TOL = 1e-8


def step_tol(dtype) -> float:
    """:data:`STEP_TOL`, or 16 epsilons where the dtype cannot resolve it (float32)."""
    import torch

    return max(STEP_TOL, 16 * float(torch.finfo(dtype).eps))


def blocks(m: int, k: int):
    """Slices of ``range(m)`` pixels holding about ``_BLOCK_ELEMENTS`` values with ``k`` lights."""
    step = max(_MIN_BLOCK, _BLOCK_ELEMENTS // max(int(k), 1))
    return [slice(i, min(i + step, m)) for i in range(0, m, step)]


def _cat(parts):
    import torch

    if isinstance(parts[0], tuple):
        return tuple(torch.cat(p, dim=0) for p in zip(*parts, strict=True))
    return torch.cat(parts, dim=0)


def _take(arrays, sl):
    return [None if a is None else a[sl] for a in arrays]


def blockwise(fn, k: int, n, *arrays):
    """``fn(n, *arrays)`` over pixel blocks, concatenated along the pixel axis (dimension 0 of
    every input and output; ``None`` inputs pass through). ``fn`` returns a tensor or a tuple."""
    parts = [fn(n[sl], *_take(arrays, sl)) for sl in blocks(n.shape[0], k)]
    return fn(n, *arrays) if not parts else parts[0] if len(parts) == 1 else _cat(parts)


def gauss_newton_step(JtJ, g):
    """The undamped steps ``-JtJ^-1 g`` (batched) and where they exist (``JtJ`` invertible)."""
    import torch

    eye = torch.eye(JtJ.shape[-1], dtype=JtJ.dtype, device=JtJ.device)
    x, info = torch.linalg.solve_ex(JtJ + 1e-15 * eye, -g[..., None])
    x = x[..., 0]
    return x, (info == 0) & torch.isfinite(x).all(-1)


def lm_done(better, c_old, c_new, c_kept, energy, lam, tiny_step):
    """A Levenberg-Marquardt pixel has converged: no longer improving (relative 1e-9), a
    negligible cost, lambda at its cap (stuck), or a negligible Gauss-Newton step."""
    return (better & (c_old - c_new <= 1e-9 * c_old)) | (c_kept <= 1e-24 * energy) \
        | (lam >= 1e9) | tiny_step


def lm_report(prob, cost, history, callback) -> bool:
    """Count an iteration of ``prob``'s solve, record its mean cost and tell the callback;
    True when the callback stops the solve."""
    from ._contract import IntermediateResult, notify

    if history is not None:
        history.append(float(cost.mean()))
    prob.iterations += 1
    return bool(notify(callback, IntermediateResult(iteration=prob.iterations,
                                                    energy=float(cost.mean()), method="model")))


def tangent_basis(n):
    """Two unit tangents (M, 3) each, orthogonal to the unit normals ``n`` (M, 3) and each other."""
    import torch

    z = torch.tensor([0.0, 0.0, 1.0], dtype=n.dtype, device=n.device).expand_as(n)
    x = torch.tensor([1.0, 0.0, 0.0], dtype=n.dtype, device=n.device).expand_as(n)
    t1 = torch.linalg.cross(n, torch.where(n[:, 2:3].abs() < 0.9, z, x))
    t1 = t1 / t1.norm(dim=1, keepdim=True)
    return t1, torch.linalg.cross(n, t1)


def tangent_derivatives(fn, k: int, n, tangents, *arrays, at=None):
    """The derivatives of ``fn(normalize(n + e t), *arrays)`` in ``e`` at 0, one per tangent
    ``t`` of ``tangents`` (each (M, 3)), by forward differences over pixel blocks; ``at`` is
    ``fn(n, *arrays)`` when the caller has it.

    Returns a list (one per tangent) of outputs shaped as ``fn``'s.

    Forward differences rather than forward-mode differentiation: a dual pass through the
    models' formulas costs 3-13 times a plain one (torch decomposes their scalar-tensor
    products in Python under forward mode), and a Gauss-Newton step needs the Jacobian only to
    about ``sqrt(eps)``: the step ``4 sqrt(eps)`` (2.4e-8 rad in float64) gives a relative error
    of about 1e-8 away from kinks (tests/test_ps_jacobian.py checks it against forward mode),
    and the fixed point the iteration converges to is set by the residual, not the Jacobian.
    """
    import torch

    h = 4 * float(torch.finfo(n.dtype).eps) ** 0.5
    out: list[list] = [[] for _ in tangents]
    for sl in blocks(n.shape[0], k):
        nb, extra = n[sl], _take(arrays, sl)
        f0 = fn(nb, *extra) if at is None else at[sl]
        for j, t in enumerate(tangents):
            nd = nb + h * t[sl]
            out[j].append((fn(nd / nd.norm(dim=1, keepdim=True), *extra) - f0) / h)
    if n.shape[0] == 0:
        return [fn(n, *arrays) for _ in tangents]
    return [parts[0] if len(parts) == 1 else torch.cat(parts, dim=0) for parts in out]
