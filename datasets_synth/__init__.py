"""Synthetic scenes rendered with the models of :mod:`reflectance`, with exact ground truth.

Surfaces with exact depth and normals (``sphere``, ``cylinder``, ``ellipsoid``, ``vase``,
``ripple``, ``peaks``, ``terrain``, ``ramp_with_step``; users' data through ``from_depth`` and
``from_normals``), light sets, orthographic and perspective cameras, attached and cast shadows,
sensor noise, anti-aliased silhouettes with a known sub-pixel occluding contour, and I/O (npz +
JSON, DiLiGenT's folder layout). Depends on :mod:`reflectance` only.
"""

from __future__ import annotations

from .bundle import SceneBundle
from .cameras import Orthographic, Perspective
from .io import export_diligent, load, save
from .lights import DirectionalLights, PointLights, hemisphere, read_lights, ring
from .mirror import MirrorSphere, mirror_points, render_mirror_sphere
from .noise import SensorNoise
from .render import SHADOW_MODES, render
from .scenes import (
    Scene,
    available_scenes,
    cylinder,
    ellipsoid,
    from_depth,
    from_normals,
    get_scene,
    peaks,
    ramp_with_step,
    ripple,
    sphere,
    terrain,
    vase,
)
from .shadows import cast_shadow_mask, cast_shadow_mask_perspective

__all__ = [
    "sphere", "cylinder", "ellipsoid", "vase", "ripple", "peaks", "terrain", "ramp_with_step",
    "from_depth", "from_normals", "get_scene", "available_scenes", "render", "save", "load",
    "export_diligent", "Scene", "SceneBundle", "Orthographic", "Perspective",
    "DirectionalLights", "PointLights", "ring", "hemisphere", "read_lights", "SensorNoise",
    "SHADOW_MODES", "cast_shadow_mask", "cast_shadow_mask_perspective", "MirrorSphere",
    "mirror_points", "render_mirror_sphere",
]
