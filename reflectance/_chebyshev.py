"""Piecewise Chebyshev tables: fit once from exact values, evaluate fast in numpy or torch.

A table is a set of panels ``[a_k, b_k]`` with Chebyshev coefficients ``C[k, :]``. Evaluation uses
Clenshaw's recurrence written against the array namespace, so torch autograd differentiates it.
"""

from __future__ import annotations

import numpy as np


def chebyshev_nodes(degree: int) -> np.ndarray:
    """The ``degree + 1`` Chebyshev points of the first kind on [-1, 1] (descending)."""
    j = np.arange(degree + 1)
    return np.cos(np.pi * (j + 0.5) / (degree + 1))


def chebyshev_coefficients(values: np.ndarray) -> np.ndarray:
    """Coefficients of the interpolant through ``values`` at :func:`chebyshev_nodes`.

    ``values`` has shape (..., degree + 1); the constant term is already halved, so that
    ``f(t) = sum_k c_k T_k(t)``.
    """
    m = values.shape[-1]
    j = np.arange(m)
    basis = np.cos(np.pi * np.outer(np.arange(m), j + 0.5) / m)  # (k, j)
    coef = (2.0 / m) * values @ basis.T
    coef[..., 0] *= 0.5
    return coef


def chop(coef: np.ndarray, rtol: float = 1e-14) -> np.ndarray:
    """Drop trailing coefficients below ``rtol`` times the largest (per row, over all rows)."""
    c = np.atleast_2d(coef)
    scale = np.abs(c).max()
    keep = np.nonzero((np.abs(c) > rtol * scale).any(axis=0))[0]
    last = int(keep[-1]) + 1 if keep.size else 1
    return coef[..., :last]


def clenshaw(t, coef, xp):
    """Evaluate ``sum_k coef[k] T_k(t)``; ``coef`` is a sequence of scalars or of arrays like t."""
    b1 = 0 * t
    b2 = 0 * t
    for c in coef[:0:-1]:
        b1, b2 = 2 * t * b1 - b2 + c, b1
    return t * b1 - b2 + coef[0]


class DyadicTable:
    """Chebyshev interpolant of ``f`` on ``[0, 1]`` with dyadic panels ``[2^-(k+1), 2^-k]``.

    Suited to functions such as Chandrasekhar's H with a ``mu log mu`` branch point at 0: on each
    panel the singularity is one panel-width away, so a fixed degree gives uniform accuracy.
    Below ``2**-n_panels`` the value ``f(0)`` is returned.
    """

    def __init__(self, f, *, n_panels: int = 40, degree: int = 20):
        self.n_panels = n_panels
        self.degree = degree
        t = chebyshev_nodes(degree)
        k = np.arange(n_panels)[:, None]
        lo = 2.0 ** -(k + 1)
        x = lo * (t + 3.0) / 2.0  # maps [-1, 1] onto [lo, 2 lo]
        values = f(x.ravel()).reshape(x.shape)
        self.coef = chebyshev_coefficients(values)  # (n_panels, degree + 1)
        # Per-panel truncation where the series has converged (most panels need far fewer terms).
        self._lengths = [chop(row).shape[-1] for row in self.coef]
        self.f0 = float(f(np.zeros(1))[0])
        self._torch_cache: dict = {}

    def _coef_for(self, xp, like):
        if xp.name == "numpy":
            return self.coef.astype(like.dtype, copy=False)
        key = (like.device, like.dtype)
        if key not in self._torch_cache:
            self._torch_cache[key] = xp.asarray(self.coef, like=like)
        return self._torch_cache[key]

    def __call__(self, x, xp):
        """Evaluate at ``x`` in [0, 1] (no checks)."""
        coef = self._coef_for(xp, x)
        xd = x.detach() if xp.name == "torch" else x
        _, e = xp.frexp(xd)
        k = xp.clip(-e, 0, self.n_panels - 1)
        tiny = xd < 2.0 ** -self.n_panels
        size = k.numel() if xp.name == "torch" else k.size
        if size == 0:
            return 0 * x
        kmin, kmax = int(k.min()), int(k.max())
        if kmin == kmax:
            # One panel (the usual case: Wolff's internal cosines live in [0.5, 1]).
            t = x * 2.0 ** (kmin + 2) - 3.0
            val = clenshaw(t, [coef[kmin, j] for j in range(self._lengths[kmin])], xp)
        elif xp.name == "numpy":
            val = np.empty_like(x)
            xf, kf, vf = x.reshape(-1), k.reshape(-1), val.reshape(-1)
            for s in range(0, xf.size, 1 << 15):  # cache-sized chunks, whole coefficient rows
                kc = kf[s:s + (1 << 15)]
                rows = coef[kc, :max(self._lengths)]
                t = xf[s:s + (1 << 15)] * np.ldexp(1.0, kc + 2).astype(x.dtype) - 3.0
                vf[s:s + (1 << 15)] = clenshaw(t, rows.T, xp)
        else:
            scale = 2.0 ** (k + 2)
            scale = scale.to(x.dtype) if xp.name == "torch" else scale.astype(x.dtype)
            t = x * scale - 3.0
            val = clenshaw(t, [xp.take(coef[:, j], k) for j in range(max(self._lengths))], xp)
        return xp.where(tiny, 0 * x + self.f0, val)


class IntervalTable:
    """Chebyshev interpolant of ``f`` on one interval ``[a, b]`` (``f`` smooth there)."""

    def __init__(self, f, a: float, b: float, *, degree: int = 40):
        self.a, self.b, self.degree = float(a), float(b), degree
        t = chebyshev_nodes(degree)
        x = self.a + (self.b - self.a) * (t + 1.0) / 2.0
        self.coef = chop(chebyshev_coefficients(f(x)))

    def __call__(self, x, xp):
        t = (2.0 * x - (self.a + self.b)) / (self.b - self.a)
        return clenshaw(t, [float(c) for c in self.coef], xp)
