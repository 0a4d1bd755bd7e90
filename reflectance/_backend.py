"""Array-namespace shim: one formula runs on numpy arrays and on torch tensors.

Each formula in :mod:`reflectance` is written once against the small namespace returned by
:func:`namespace` (the habit of SciPy's ``array_namespace``). Only the handful of functions whose
numpy and torch spellings differ are wrapped here; torch is imported lazily, so
``import reflectance`` stays fast and works without touching torch.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np


def is_torch(x: Any) -> bool:
    """True when ``x`` is a torch tensor (without importing torch)."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


class _Numpy:
    name = "numpy"
    pi = np.pi
    sqrt = staticmethod(np.sqrt)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    tan = staticmethod(np.tan)
    atan = staticmethod(np.arctan)
    atan2 = staticmethod(np.arctan2)
    abs = staticmethod(np.abs)
    log = staticmethod(np.log)
    exp = staticmethod(np.exp)
    floor = staticmethod(np.floor)
    where = staticmethod(np.where)
    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)
    clip = staticmethod(np.clip)
    matmul = staticmethod(np.matmul)
    isnan = staticmethod(np.isnan)
    frexp = staticmethod(np.frexp)
    zeros_like = staticmethod(np.zeros_like)
    ones_like = staticmethod(np.ones_like)

    @staticmethod
    def sum(x, axis=None):
        return np.sum(x, axis=axis)

    @staticmethod
    def asarray(x, like=None):
        """``x`` as an array with the dtype of ``like`` (when given)."""
        if like is None:
            return np.asarray(x)
        return np.asarray(x, dtype=like.dtype)

    @staticmethod
    def take(table, index):
        return table[index]

    @staticmethod
    def to_numpy(x):
        return np.asarray(x)


class _Torch:
    name = "torch"
    pi = np.pi

    def __init__(self) -> None:
        import torch

        self._t = torch
        for fn in ("sqrt", "sin", "cos", "tan", "atan", "atan2", "abs", "log", "exp", "floor",
                   "matmul", "isnan", "frexp", "zeros_like", "ones_like"):
            setattr(self, fn, getattr(torch, fn))

    def where(self, cond, a, b):
        return self._t.where(cond, a, b)

    def maximum(self, x, y):
        if isinstance(y, (int, float)):
            return self._t.clamp(x, min=y)
        if isinstance(x, (int, float)):
            return self._t.clamp(y, min=x)
        return self._t.maximum(x, y)

    def minimum(self, x, y):
        if isinstance(y, (int, float)):
            return self._t.clamp(x, max=y)
        if isinstance(x, (int, float)):
            return self._t.clamp(y, max=x)
        return self._t.minimum(x, y)

    def clip(self, x, lo, hi):
        return self._t.clamp(x, min=lo, max=hi)

    def sum(self, x, axis=None):
        return self._t.sum(x) if axis is None else self._t.sum(x, dim=axis)

    def asarray(self, x, like=None):
        """``x`` as a tensor on the device and with the dtype of ``like`` (when given)."""
        if like is None:
            return self._t.as_tensor(x)
        return self._t.as_tensor(x, dtype=like.dtype, device=like.device)

    def take(self, table, index):
        return table[index]

    @staticmethod
    def to_numpy(x):
        return x.detach().cpu().numpy()


NUMPY = _Numpy()
_TORCH: _Torch | None = None


def namespace(*arrays: Any):
    """The namespace for ``arrays``: torch's shim if any is a tensor, else numpy's."""
    global _TORCH
    if any(is_torch(a) for a in arrays):
        if _TORCH is None:
            _TORCH = _Torch()
        return _TORCH
    return NUMPY


def float_dtype(dtype) -> np.dtype:
    """skimage's policy: float32 and float64 are kept, float16 becomes float32, others float64."""
    dtype = np.dtype(dtype)
    if dtype == np.float16:
        return np.dtype(np.float32)
    if dtype in (np.float32, np.float64):
        return dtype
    return np.dtype(np.float64)
