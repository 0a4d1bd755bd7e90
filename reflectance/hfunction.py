r"""Chandrasekhar's H-function for isotropic scattering with single-scattering albedo ``p``.

:math:`H` solves (Chandrasekhar, *Radiative Transfer*, 1950, eq. V.8 with :math:`\Psi = p/2`)

.. math:: H(\mu) = 1 + \frac{p}{2}\,\mu\,H(\mu) \int_0^1 \frac{H(\mu')}{\mu + \mu'}\,d\mu' .

``method="exact"`` (the default) evaluates a per-``p`` table built from the exact integral
representation (docs/reflectance.md section 2.2, form B)

.. math:: \ln H(\mu) = -\frac{1}{\pi}\int_0^{\pi/2} \ln\bigl(1 - p\,g(\tan u/\mu)\bigr)\,du,
          \qquad g(s) = \arctan(s)/s,

with Chebyshev interpolation of degree 20 on dyadic panels of :math:`[0, 1]` (the ``mu log mu``
branch point at 0 is one panel-width from every panel), accurate to about 1e-13 absolute.
``method="quadrature"`` evaluates form B directly (slow; the table's source).
``method="approx", order=N`` is the seed's N-th approximation (discrete ordinates), which converges
only like 1/N^2 and must not be used where the exact H is meant.
"""

from __future__ import annotations

import warnings
from functools import lru_cache
from typing import Any

import numpy as np
from scipy.optimize import brentq

from ._backend import namespace
from ._chebyshev import DyadicTable
from ._validation import as_float_array, check_choice, check_finite, check_real

__all__ = ["h_function", "H_METHODS"]

H_METHODS = ("exact", "quadrature", "approx")

# Gauss-Legendre rule for the u-integral of form B: dyadic panels toward u = 0, where the
# integrand has a log singularity for p = 1 and, for small mu, its transition at u ~ mu.
_U_PANELS = 64
_U_NODES = 24


@lru_cache(maxsize=1)
def _u_rule() -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(_U_NODES)
    nodes, weights = [], []
    for j in range(_U_PANELS):
        hi = (np.pi / 2) * 2.0**-j
        lo = hi / 2
        nodes.append(lo + (hi - lo) * (x + 1) / 2)
        weights.append(w * (hi - lo) / 2)
    return np.concatenate(nodes), np.concatenate(weights)


def _one_minus_g(s: np.ndarray) -> np.ndarray:
    """1 - atan(s)/s with a series for small s (no cancellation)."""
    out = np.empty_like(s)
    small = s < 0.1
    z = s[small] ** 2
    # 1 - atan(s)/s = sum_{k>=1} (-1)^(k+1) s^(2k) / (2k + 1)
    acc = np.zeros_like(z)
    for k in range(9, 0, -1):
        acc = z * ((-1) ** (k + 1) / (2 * k + 1) + acc)
    out[small] = acc
    big = ~small
    out[big] = 1.0 - np.arctan(s[big]) / s[big]
    return out


def _h_quadrature(mu: np.ndarray, p: float) -> np.ndarray:
    """Form B by a fixed dyadic Gauss-Legendre rule (float64, about 1e-14)."""
    mu = np.asarray(mu, dtype=np.float64)
    out = np.ones(mu.shape)
    flat = mu.ravel()
    res = out.ravel()
    pos = np.flatnonzero(flat > 0)
    u, w = _u_rule()
    tan_u = np.tan(u)
    for start in range(0, pos.size, 2048):
        idx = pos[start:start + 2048]
        s = tan_u[None, :] / flat[idx, None]
        integrand = np.log((1.0 - p) + p * _one_minus_g(s))
        res[idx] = np.exp(-(integrand @ w) / np.pi)
    return out


@lru_cache(maxsize=64)
def _table(p: float) -> DyadicTable:
    return DyadicTable(lambda x: _h_quadrature(x, p), n_panels=60, degree=20)


@lru_cache(maxsize=64)
def approx_nodes(order: int, p: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete-ordinate nodes ``mu_j`` and roots ``k_alpha`` of the N-th approximation.

    ``mu_j`` are the positive zeros of the Legendre polynomial P_2N, ``a_j`` the matching
    Gauss weights (sum 1), and ``k_alpha`` the positive roots of the characteristic equation
    ``1 = p sum_j a_j / (1 - k^2 mu_j^2)`` (Chandrasekhar 1950, eq. V.12; the seed's formula).
    """
    x, w = np.polynomial.legendre.leggauss(2 * order)
    pos = x > 0
    mu, a = x[pos][::-1], w[pos][::-1]  # mu descending: mu[0] is the largest

    def f(s):
        return p * np.sum(a / (1.0 - s * mu**2)) - 1.0

    poles = 1.0 / mu**2  # ascending
    roots = []
    # First root in (0, 1/mu_max^2); for p = 1 it is k = 0.
    if p == 1.0:
        roots.append(0.0)
    else:
        hi = poles[0] * (1 - 1e-15)
        roots.append(brentq(f, 0.0, hi, xtol=1e-300, rtol=1e-15, maxiter=500))
    for j in range(order - 1):
        lo, hi = poles[j], poles[j + 1]
        d = (hi - lo) * 1e-13
        roots.append(brentq(f, lo + d, hi - d, xtol=1e-300, rtol=1e-15, maxiter=500))
    k = np.sqrt(np.asarray(roots))
    return mu, k


def _h_approx(mu, p: float, order: int, xp):
    nodes, k = approx_nodes(order, p)
    num = 1 + 0 * mu
    for m_i in nodes:
        num = num * (mu + float(m_i)) / float(m_i)
    for k_a in k:
        num = num / (1 + float(k_a) * mu)
    return num


def h_function(mu: Any, p: float, *, method: str = "exact", order: int | None = None):
    r"""Chandrasekhar's H-function :math:`H(\mu)` for isotropic scattering.

    Parameters
    ----------
    mu : array_like or Tensor, values in [0, 1]
        Direction cosine.
    p : float
        Single-scattering albedo, :math:`0 < p \le 1` (the seed's symbol; :math:`\varpi` elsewhere).
    method : {"exact", "quadrature", "approx"}
        ``"exact"``: table from the exact integral representation, about 1e-13 absolute, fast on
        large arrays and differentiable in torch. ``"quadrature"``: the integral evaluated directly
        (numpy only, slow). ``"approx"``: the seed's N-th approximation, needs ``order``.
    order : int, optional
        ``N`` for ``method="approx"``.

    Returns
    -------
    H : array like ``mu`` (numpy in, numpy out; torch in, torch out)

    Notes
    -----
    ``H(0) = 1``; for ``p = 1``, ``int_0^1 mu H dmu = 2/sqrt(3)``. See docs/reflectance.md
    section 2 and Chandrasekhar (1950), chapter V.

    Examples
    --------
    >>> round(float(h_function(1.0, 1.0)), 6)
    2.907811
    """
    check_choice(method, "method", H_METHODS)
    p = check_real(p, "p", low=0.0, high=1.0, low_inclusive=False)
    mu = as_float_array(mu, "mu")
    check_finite(mu, "mu")
    if bool(((mu < 0) | (mu > 1)).any()):
        raise ValueError("mu must be a direction cosine in [0, 1]")
    xp = namespace(mu)
    if method == "approx":
        if order is None or isinstance(order, bool) or not isinstance(order, (int, np.integer)) \
                or order < 1:
            raise ValueError(f"order must be a positive integer for method='approx', got {order!r}")
        return _h_approx(mu, p, int(order), xp)
    if order is not None:
        warnings.warn(f"order is ignored by method={method!r}", RuntimeWarning, stacklevel=2)
    if method == "quadrature":
        if xp.name != "numpy":
            raise ValueError("method='quadrature' takes numpy input; use method='exact' for torch")
        return _h_quadrature(mu, p).astype(mu.dtype, copy=False)
    return _table(p)(mu, xp)


def h_exact(mu, p: float, xp):
    """The table evaluation without checks (for models on their hot path)."""
    return _table(float(p))(mu, xp)
