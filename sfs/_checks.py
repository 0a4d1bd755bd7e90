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


def check_K(K: Any) -> np.ndarray | None:
    """``K`` as a float (3, 3) intrinsic matrix (None passes through); raises when malformed."""
    if K is None:
        return None
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"K must be a finite 3x3 intrinsic matrix with fx, fy > 0; got "
                         f"shape {K.shape}")
    return K


def as_float_image(images: Any, name: str = "images") -> np.ndarray:
    """Float pixel values: 8/16-bit integers scaled to [0, 1], float32/64 kept, numbers cast."""
    imgs = np.asarray(images)
    if imgs.dtype == np.uint8:
        return imgs.astype(np.float32) / 255.0
    if imgs.dtype == np.uint16:
        return imgs.astype(np.float32) / 65535.0
    if imgs.dtype in (np.float32, np.float64):
        return imgs
    if not np.issubdtype(imgs.dtype, np.number) or np.issubdtype(imgs.dtype, np.complexfloating):
        raise ValueError(f"{name} must be real numbers, got dtype {imgs.dtype}")
    return imgs.astype(np.float64)
