r"""Wolff-Oren-Nayar (1998), **experimental**: rough facets with smooth-dielectric reflectance.

L. B. Wolff, S. K. Nayar and M. Oren, "Improved diffuse reflection models for computer vision",
IJCV 30(1):55-71, 1998. The 1998 text has not been checked (docs/reflectance.md section 6): this
is the form that later shape-from-shading work attributes to it, the qualitative Oren-Nayar model
with its A term weighted by Wolff's two Fresnel transmissions at the macroscopic angles. Only
its two limits are tested (sigma = 0: Wolff; n -> 1: qualitative Oren-Nayar); do not rely on its
values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ._base import ReflectanceModel
from ._validation import check_real
from .fresnel import transmission_cos
from .oren_nayar import oren_nayar_angles

__all__ = ["WolffOrenNayar"]


@dataclass(frozen=True)
class WolffOrenNayar(ReflectanceModel):
    r"""Experimental Wolff-Oren-Nayar model (see the module docstring).

    .. math::

        f_r = \frac{\rho}{\pi}\Bigl\{A\,[1 - F(\theta_i, n)][1 - F(\theta_r, n)]
              + B \max(0, \cos\phi) \sin\alpha \tan\beta\Bigr\}

    Parameters
    ----------
    albedo : float
        :math:`\rho \ge 0`.
    n : float
        Relative refractive index, > 1.
    sigma : float
        Facet slope standard deviation in radians, >= 0.
    """

    albedo: float = 1.0
    n: float = 1.5
    sigma: float = 0.0

    name = "wolff-oren-nayar"
    experimental: ClassVar[bool] = True
    energy_bound = False

    def __post_init__(self):
        object.__setattr__(self, "albedo", check_real(self.albedo, "albedo", low=0.0))
        object.__setattr__(self, "n", check_real(self.n, "n", low=1.0, low_inclusive=False))
        object.__setattr__(self, "sigma", check_real(self.sigma, "sigma", low=0.0,
                                                     high=np.pi / 2))

    def _brdf(self, cos_i, cos_r, cos_phi, xp):
        s2 = self.sigma**2
        a = 1 - 0.5 * s2 / (s2 + 0.33)
        b = 0.45 * s2 / (s2 + 0.09)
        sin_a, tan_b, _, _ = oren_nayar_angles(cos_i, cos_r, xp)
        t = transmission_cos(cos_i, self.n, xp) * transmission_cos(cos_r, self.n, xp)
        return self.albedo / np.pi * (a * t + b * xp.maximum(cos_phi, 0.0) * sin_a * tan_b)
