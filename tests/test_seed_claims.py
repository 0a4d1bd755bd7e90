"""The seed's quantitative claims (docs/reflectance.md section 7), asserted loosely.

``benchmarks/seed_claims.py`` prints the same numbers precisely.
"""

from __future__ import annotations

import numpy as np
import pytest

from reflectance import Lambert, Wolff
from reflectance.profiles import (
    cylinder_maximum,
    cylinder_profile,
    lambert_deviation,
    lambert_validity_angle,
)

SEED = Wolff(n=1.7, p=0.95)  # the paper's eq. 3, rho constant


def test_claim_i_lambert_holds_within_5_percent_below_about_50_degrees():
    a = np.degrees(lambert_validity_angle(SEED, 0.05))
    assert 45.0 <= a <= 55.0
    # Far outside it the deviation is large (the seed: "strongly" beyond 50 degrees).
    assert abs(float(lambert_deviation(SEED, np.radians(80), np.radians(80)))) > 0.5


def test_claim_ii_cylinder_lit_at_90_degrees():
    m = cylinder_maximum(SEED, np.pi / 2)
    # The maximum sits at about 65 degrees of orientation: it is the emittance angle theta_r
    # (theta_i = 90 - theta_r ~ 25 degrees), about 10% of the radius in from the contour.
    assert 60.0 <= np.degrees(m.theta_r) <= 70.0
    assert np.degrees(m.theta_i + m.theta_r) == pytest.approx(90.0, abs=1e-6)
    assert 0.07 <= m.contour_distance <= 0.13
    # Brightness falls to zero at the contour.
    assert float(cylinder_profile(SEED, np.pi / 2, [-np.pi / 2])[0]) == pytest.approx(0, abs=1e-15)
    # Lambert: monotonic, maximum at the contour itself.
    psi = np.linspace(-np.pi / 2, 0, 500)
    lam = cylinder_profile(Lambert(), np.pi / 2, psi)
    assert np.all(np.diff(lam) < 0)
    assert cylinder_maximum(Lambert(), np.pi / 2).contour_distance == pytest.approx(0, abs=1e-6)


def test_claim_iii_light_at_60_degrees():
    wolff = np.degrees(cylinder_maximum(SEED, np.pi / 3).orientation)
    lambert = np.degrees(cylinder_maximum(Lambert(), np.pi / 3).orientation)
    assert lambert == pytest.approx(-60.0, abs=1e-3)
    assert -55.0 <= wolff <= -45.0
