"""The library's conventions (frame, pixel coordinates, gradient signs, radiometric scale).

They are stated once, in :mod:`reflectance.conventions` (the lowest layer, so every package can
link to it); this module re-exports it for solver code.
"""

from __future__ import annotations

from reflectance.conventions import __doc__ as _doc
from reflectance.conventions import gradients_to_normals, normals_to_gradients

__doc__ = (__doc__ or "") + "\n" + (_doc or "")
__all__ = ["gradients_to_normals", "normals_to_gradients"]
