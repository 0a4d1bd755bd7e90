"""Solvers for shape from shading, photometric stereo, normal integration and occluding contours.

The solvers accept any model of :mod:`reflectance`. This release has the command line
(``sfs info``); the solvers arrive with their issues (photometric stereo, integration, shape
from shading, contours), under the names of DESIGN.md's public API.
"""

from __future__ import annotations

from reflectance import __version__

from .cli import main

__all__ = ["main", "__version__"]
