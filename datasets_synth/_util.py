"""Small shared helpers of the renderer."""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np


def check_shape2(shape: Any, name: str = "shape") -> tuple[int, int]:
    """``(H, W)`` as two positive ints."""
    try:
        h, w = (int(s) for s in shape)
        ok = all(isinstance(s, numbers.Integral) or float(s).is_integer() for s in shape)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (H, W), two positive integers; got {shape!r}") from None
    if not ok or h <= 0 or w <= 0:
        raise ValueError(f"{name} must be (H, W), two positive integers; got {shape!r}")
    return h, w


def as_rng(rng: Any) -> np.random.Generator:
    """A numpy Generator from ``None``, an int seed or a Generator (never global state)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or (isinstance(rng, numbers.Integral) and not isinstance(rng, bool)):
        return np.random.default_rng(rng)
    raise ValueError(f"rng must be None, an int seed or a numpy Generator; got {rng!r}")


def pixel_grid(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Image coordinates ``(x, y)`` of the pixel centres: x = column, y = row."""
    h, w = shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    return x, y


def subpixel_offsets(s: int) -> np.ndarray:
    """The ``s`` stratified offsets in (-0.5, 0.5) of an s x s supersampling grid."""
    return (np.arange(s) + 0.5) / s - 0.5
