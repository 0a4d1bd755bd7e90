from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

torch.set_num_threads(2)

# Tolerances per dtype (kornia's _DTYPE_PRECISIONS habit).
TOL = {np.float64: 1e-12, np.float32: 2e-6, torch.float64: 1e-12, torch.float32: 2e-6}


def data_dir() -> Path | None:
    """Real data: $SFS_DATA, else ../shared/data beside the checkout; None when absent."""
    env = os.environ.get("SFS_DATA")
    cand = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data"
    return cand if cand.is_dir() else None


# Marks for tests that need ../shared/data (or $SFS_DATA): skipped with the reason when absent.
REALDATA = [
    pytest.mark.realdata,
    pytest.mark.skipif(data_dir() is None, reason="real data not found: set SFS_DATA or put "
                       "../shared/data beside the checkout"),
]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_normals(rng, shape, min_z=0.0):
    """Unit normals with n_z >= min_z."""
    v = rng.normal(size=tuple(shape) + (3,))
    v[..., 2] = np.abs(v[..., 2]) + min_z
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
