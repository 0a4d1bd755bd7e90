"""Synthetic scenes rendered with the models of :mod:`reflectance`, with exact ground truth.

The renderer (surfaces, lights, cameras, noise, anti-aliased silhouettes with sub-pixel
contours, DiLiGenT export) is issue 3 and not yet here; this package depends on
:mod:`reflectance` only and is imported by ``sfs.cli`` and ``benchmarks/`` alone.
"""

from __future__ import annotations

__all__: list[str] = []
