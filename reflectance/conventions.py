r"""The library's geometric and radiometric conventions, stated once.

Every function that touches geometry follows this module; docstrings link here.

Camera frame (DiLiGenT's)::

          y (up, rows shrink)
          ^
          |
          |
          o-----> x (right, columns grow)
         /
        z (toward the viewer)

* Row 0 is the top of the image. Pixel (row ``i``, column ``j``) has its centre at image
  coordinates ``(x, y) = (j, i)``; contour points are ``(N, 2)`` arrays of ``(x, y)`` (OpenCV's
  order). Because rows grow downward while ``y`` grows upward, ``y_camera = -row`` up to an offset.
* Orthographic depth ``z`` is the height toward the viewer; perspective depth is the distance along
  the optical axis.
* Surface gradients: ``p = dz/dx``, ``q = dz/dy`` in the frame above (per pixel), and the unit
  normal is

  .. math:: \mathbf n = \frac{(-p, -q, 1)}{\sqrt{1 + p^2 + q^2}} .

* Light and view directions are unit vectors pointing *from the surface toward* the light and the
  viewer. The default view is ``(0, 0, 1)`` (orthographic camera).
* Angles are in radians in the API; degrees only in printed reports and metric names (``*_deg``).

Radiometry:

* ``model.brdf(cos_i, cos_r, cos_phi)`` is the physical BRDF :math:`f_r` in sr\ :sup:`-1`.
* ``model.radiance(normals, light, view, irradiance)`` is
  :math:`L_r = E_0 f_r \cos\theta_i`, with :math:`E_0` the irradiance measured normal to the
  beam. ``Lambert(albedo=1)`` under a unit light therefore gives :math:`\max(0, n\cdot l)/\pi`:
  one physical scale everywhere (multiply by :math:`\pi` for the SfS habit
  :math:`\rho\, n\cdot l`).
* Attached shadows (:math:`n\cdot l \le 0`) and normals facing away from the viewer
  (:math:`n\cdot v \le 0`) give zero radiance.
* The azimuth difference :math:`\phi = \phi_r - \phi_i` is measured about the normal;
  :math:`\cos\phi = 1` when light and viewer lie on the same side (back-scatter).
"""

from __future__ import annotations

from typing import Any

from ._backend import namespace
from ._validation import as_float_array, check_finite, check_shape

__all__ = ["gradients_to_normals", "normals_to_gradients"]


def gradients_to_normals(p: Any, q: Any):
    r"""Unit normals from surface gradients, :math:`n = (-p, -q, 1)/\sqrt{1+p^2+q^2}`.

    Parameters
    ----------
    p, q : array_like or torch.Tensor, shape (...)
        ``dz/dx`` and ``dz/dy`` in the camera frame of :mod:`reflectance.conventions`.

    Returns
    -------
    normals : ndarray or Tensor, shape (..., 3)
    """
    p = as_float_array(p, "p")
    q = as_float_array(q, "q", like=p)
    check_finite(p, "p")
    check_finite(q, "q")
    xp = namespace(p, q)
    if xp.name == "torch":
        import torch

        p, q = torch.broadcast_tensors(p, q)
        inv = torch.rsqrt(1 + p * p + q * q)
        return torch.stack([-p * inv, -q * inv, inv], dim=-1)
    import numpy as np

    p, q = np.broadcast_arrays(p, q)
    inv = 1.0 / np.sqrt(1 + p * p + q * q)
    return np.stack([-p * inv, -q * inv, inv], axis=-1)


def normals_to_gradients(normals: Any):
    """Surface gradients ``(p, q)`` of normals with ``n_z > 0`` (the inverse of the above).

    Parameters
    ----------
    normals : array_like or torch.Tensor, shape (..., 3)

    Returns
    -------
    p, q : arrays of shape (...)

    Raises
    ------
    ValueError
        When a normal has ``n_z <= 0`` (its gradient is infinite or undefined).
    """
    n = as_float_array(normals, "normals")
    check_shape(n, "*,3", "normals")
    check_finite(n, "normals")
    nz = n[..., 2]
    if bool((nz <= 0).any()):
        raise ValueError("normals must have n_z > 0 to have finite gradients p, q")
    return -n[..., 0] / nz, -n[..., 1] / nz
