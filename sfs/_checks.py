"""Input checks shared by the solvers of :mod:`sfs`."""

from __future__ import annotations

from typing import Any

import numpy as np


def as_mask(mask: Any, shape: tuple[int, int], *, what: str = "solve") -> np.ndarray:
    """``mask`` as an (H, W) bool array (all pixels when None); raises when empty or misshapen."""
    if mask is None:
        m = np.ones(shape, bool)
    else:
        m = np.asarray(mask)
        if m.shape != tuple(shape):
            raise ValueError(f"mask must have shape (H, W) = {tuple(shape)}, got {m.shape}")
        m = m.astype(bool)
    if not m.any():
        raise ValueError(f"mask is empty (no pixel to {what})")
    return m
