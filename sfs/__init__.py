"""Solvers for shape from shading, photometric stereo, normal integration and occluding contours.

The solvers accept any model of :mod:`reflectance`. In this release: photometric stereo
(``photometric_stereo``), the readers of real data (``read_diligent``, ``read_folder``), metrics
(``angular_error``, ``error_summary``) and the command line (``sfs info | render | ps``).
Integration, shape from shading and contours arrive with their issues, under the names of
DESIGN.md's public API.
"""

from __future__ import annotations

from reflectance import __version__

from .capture import Capture
from .cli import main
from .integration import INTEGRATION_METHODS, IntegrationResult, integrate
from .io import read_diligent, read_folder
from .metrics import angular_error, error_summary
from .photometric_stereo import PS_METHODS, PSResult, photometric_stereo

__all__ = ["main", "__version__", "photometric_stereo", "PSResult", "PS_METHODS", "integrate",
           "IntegrationResult", "INTEGRATION_METHODS",
           "read_diligent", "read_folder", "Capture", "angular_error", "error_summary"]
