"""Photometric stereo on images that another renderer made: Mitsuba 3's path tracer.

Renders, under a perspective camera and one directional light per image, Mitsuba's smooth
``plastic`` (``int_ior`` 1.5, ``nonlinear`` false) and GGX ``roughplastic`` (alpha 0.2 and 0.4) on

* ``sphere``: one analytic sphere (no cast shadows, no interreflection); its normals and mask
  come from the ray-sphere intersection through each pixel centre (the mask keeps the pixels
  whose whole footprint lies on the sphere);
* ``mesh``: a height field of Gaussian bumps (a smooth-shaded triangle mesh with analytic vertex
  normals) with cast shadows and interreflections; its normals and mask come from Mitsuba's
  ``aov`` integrator (``sh_normal`` averaged over each pixel's footprint; pixels whose averaged
  normal is shorter than ``MIXED_PIXEL_NORM`` straddle an occlusion edge and are left out);
  ``mesh-direct`` is the same with direct light only (``--scenes sphere,mesh,mesh-direct``),

and evaluates the library's photometric stereo on them: robust Lambert, and the model-based
solver with the true family (Wolff for smooth plastic; Wolff + GGX with fitted ``n`` and
``roughness`` for rough plastic), given the camera's ``K``.

Frames: the scene's world frame is the library's camera frame (x right, y up, z toward the
camera; docs/conventions.md). Mitsuba's camera sits at ``(0, 0, DISTANCE)`` looking down -z
with up +y (its ``look_at`` puts world +x on the image's right and row 0 at the top), so a
world normal is a library normal, and a library light direction ``l`` (toward the light) is
Mitsuba's ``directional`` emitter with ``direction = -l`` (the way the light travels). The
intrinsics of a film ``W x H`` with horizontal field of view ``fov`` are
``f = (W / 2) / tan(fov / 2)``, ``c = (W / 2 - 1/2, H / 2 - 1/2)``: Mitsuba's pixel ``j`` covers
``[j, j + 1)`` of the film, the library's pixel centres are integers.

Radiometry: the ``directional`` emitter's ``irradiance`` is the irradiance normal to the beam,
so with ``irradiance = 1`` an image is radiance per unit irradiance, the library's scale
(``Lambert(albedo=rho)`` gives ``rho / pi * max(0, n . l)``). Images are linear (HDR) float
arrays, box-filtered, the mean of Mitsuba's RGB channels (grey materials).

    python benchmarks/mitsuba_ps_set.py [--out DIR] [--size 128] [--lights 24] [--spp 64]
        [--stride 2] [--scenes sphere,mesh] [--materials plastic,...] [--json FILE]

writes ``DIR/<scene>_<material>.npz`` (``images`` (K, H, W), ``light_directions`` (K, 3),
``mask`` (H, W), ``normals`` (H, W, 3), ``K`` (3, 3)) and ``benchmarks/results/mitsuba_ps.json``.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DISTANCE = 5.0  # camera height above the origin, scene units
FOV_DEG = 30.0  # horizontal field of view
SPHERE = ((0.0, 0.0, 0.0), 1.0)  # centre, radius
MIXED_PIXEL_NORM = 0.999
MATERIALS = ("plastic", "roughplastic-0.2", "roughplastic-0.4")
# (x, y, height, width) of the mesh's Gaussian bumps
BUMPS = ((-0.55, 0.45, 0.60, 0.26), (0.55, 0.40, 0.65, 0.28), (0.05, -0.45, 0.55, 0.22),
         (-0.70, -0.65, 0.45, 0.18), (0.75, -0.60, 0.40, 0.16))
_VARIANT = "scalar_rgb"  # llvm_ad_rgb fails to compile its kernels on some CPUs


def load_mitsuba(variant: str = _VARIANT):
    """Import Mitsuba 3 and select ``variant``.

    Parameters
    ----------
    variant : str
        A Mitsuba variant (``"scalar_rgb"`` by default).

    Returns
    -------
    module
        The ``mitsuba`` module.
    """
    import mitsuba as mi

    mi.set_variant(variant)
    return mi


def intrinsics(width: int, height: int, fov_deg: float = FOV_DEG) -> np.ndarray:
    """The OpenCV intrinsics of Mitsuba's ``perspective`` sensor (``fov_axis="x"``).

    Parameters
    ----------
    width, height : int
        Film size in pixels.
    fov_deg : float
        Horizontal field of view, degrees.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        ``K`` with square pixels and the principal point at the film's centre.
    """
    f = 0.5 * width / math.tan(math.radians(fov_deg) / 2)
    return np.array([[f, 0.0, width / 2 - 0.5], [0.0, f, height / 2 - 0.5], [0.0, 0.0, 1.0]])


def pixel_rays(K: np.ndarray, shape: tuple[int, int], offset: tuple[float, float] = (0.0, 0.0)
               ) -> np.ndarray:
    """Unit ray directions from the camera through pixel points, in the library's frame.

    Parameters
    ----------
    K : numpy.ndarray, shape (3, 3)
        Intrinsics.
    shape : (int, int)
        ``(H, W)``.
    offset : (float, float)
        ``(du, dv)`` added to the pixel centres (``(-0.5, -0.5)``: the top-left corners).

    Returns
    -------
    numpy.ndarray, shape (H, W, 3)
        Directions of travel (away from the camera: negative z).
    """
    v, u = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    pix = np.stack([u + offset[0], v + offset[1], np.ones_like(u)], -1)
    r = pix @ np.linalg.inv(K).T
    d = r * np.array([1.0, -1.0, -1.0])  # OpenCV (y down, z forward) -> library
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _hit_sphere(d, origin, centre, radius):
    """Nearest ray-sphere distance per ray (NaN on a miss)."""
    oc = np.asarray(origin, float) - np.asarray(centre, float)
    b = d @ oc
    disc = b * b - (oc @ oc - radius * radius)
    with np.errstate(invalid="ignore"):
        return np.where(disc > 0, -b - np.sqrt(np.clip(disc, 0, None)), np.nan)


def sphere_geometry(K: np.ndarray, shape: tuple[int, int], centre=SPHERE[0],
                    radius: float = SPHERE[1], distance: float = DISTANCE,
                    offset: tuple[float, float] = (0.0, 0.0)):
    """Exact normals at the pixel centres and the fully covered pixels of a sphere.

    Parameters
    ----------
    K : numpy.ndarray, shape (3, 3)
        Intrinsics of the camera at ``(0, 0, distance)`` looking down -z.
    shape : (int, int)
        ``(H, W)``.
    centre : sequence of 3 float
        Sphere centre (library frame).
    radius : float
        Sphere radius.
    distance : float
        Camera height.
    offset : (float, float)
        ``(du, dv)``: the normals at these offsets from the pixel centres instead.

    Returns
    -------
    normals : numpy.ndarray, shape (H, W, 3)
        Unit normals where the centre ray hits (zeros elsewhere).
    mask : numpy.ndarray, shape (H, W) bool
        Pixels whose four corners' rays hit the sphere (the whole footprint is on it).
    """
    origin = np.array([0.0, 0.0, distance])
    d = pixel_rays(K, shape, offset)
    t = _hit_sphere(d, origin, centre, radius)
    hit = np.isfinite(t)
    p = origin + np.nan_to_num(t)[..., None] * d
    normals = np.where(hit[..., None], (p - np.asarray(centre, float)) / radius, 0.0)
    mask = hit.copy()
    for off in ((-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)):
        mask &= np.isfinite(_hit_sphere(pixel_rays(K, shape, off), origin, centre, radius))
    return normals, mask


def bsdf(material: str, reflectance: float = 0.5) -> dict:
    """Mitsuba's BSDF dictionary for ``material``.

    Parameters
    ----------
    material : str
        ``"diffuse"``, ``"plastic"`` or ``"roughplastic-<alpha>"`` (GGX).
    reflectance : float
        The diffuse reflectance.

    Returns
    -------
    dict
        For ``mitsuba.load_dict``.

    Raises
    ------
    ValueError
        ``material`` is none of these.
    """
    grey = {"type": "rgb", "value": float(reflectance)}
    if material == "diffuse":
        return {"type": "diffuse", "reflectance": grey}
    if material == "plastic":
        return {"type": "plastic", "int_ior": 1.5, "ext_ior": 1.0, "nonlinear": False,
                "diffuse_reflectance": grey}
    if material.startswith("roughplastic-"):
        return {"type": "roughplastic", "distribution": "ggx", "int_ior": 1.5, "ext_ior": 1.0,
                "alpha": float(material.split("-", 1)[1]), "nonlinear": False,
                "diffuse_reflectance": grey}
    raise ValueError(f"material must be 'diffuse', 'plastic' or 'roughplastic-<alpha>', "
                     f"got {material!r}")


def scene_dict(mi, shapes: dict, shape: tuple[int, int], *, spp: int, integrator: dict,
               fov_deg: float = FOV_DEG, distance: float = DISTANCE, sampler: str = "independent"
               ) -> dict:
    """A scene: the camera of :func:`intrinsics`, ``shapes``, one directional light.

    Parameters
    ----------
    mi : module
        Mitsuba, with its variant set.
    shapes : dict
        Mitsuba shape dictionaries by name.
    shape : (int, int)
        ``(H, W)``.
    spp : int
        Samples per pixel.
    integrator : dict
        Mitsuba integrator dictionary.
    fov_deg, distance : float
        Horizontal field of view (degrees) and camera height.
    sampler : str
        Mitsuba sampler type.

    Returns
    -------
    dict
        For ``mitsuba.load_dict``; the light (``"light"``) shines straight down until moved.
    """
    h, w = shape
    sensor = {"type": "perspective", "fov": float(fov_deg), "fov_axis": "x",
              "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, distance],
                                                         target=[0, 0, 0], up=[0, 1, 0]),
              "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"},
                       "pixel_format": "rgb"},
              "sampler": {"type": sampler, "sample_count": int(spp)}}
    return {"type": "scene", "integrator": integrator, "sensor": sensor, **shapes,
            "light": {"type": "directional", "direction": [0.0, 0.0, -1.0],
                      "irradiance": {"type": "rgb", "value": 1.0}}}


def _light_transform(mi, toward):
    """The ``directional`` emitter's ``to_world`` for a light toward ``toward`` (its local +z is
    the direction of travel, ``-toward``)."""
    d = -np.asarray(toward, float) / np.linalg.norm(toward)
    up = [0.0, 1.0, 0.0] if abs(d[1]) < 0.9 else [1.0, 0.0, 0.0]
    return mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=d.tolist(), up=up)


def render_images(mi, scene: dict, lights: np.ndarray, *, spp: int, seed: int = 0
                  ) -> np.ndarray:
    """One linear image per light.

    Parameters
    ----------
    mi : module
        Mitsuba, with its variant set.
    scene : dict
        From :func:`scene_dict`.
    lights : numpy.ndarray, shape (K, 3)
        Unit directions toward the lights, library frame.
    spp : int
        Samples per pixel.
    seed : int
        Seed of the first image (image k uses ``seed + k``).

    Returns
    -------
    numpy.ndarray, shape (K, H, W)
        Radiance per unit irradiance (the mean of the RGB channels), float64.
    """
    sc = mi.load_dict(scene)
    params = mi.traverse(sc)
    out = []
    for k, lgt in enumerate(np.asarray(lights, float)):
        params["light.to_world"] = _light_transform(mi, lgt)
        params.update()
        img = np.array(mi.render(sc, spp=int(spp), seed=int(seed + k)), dtype=np.float64)
        out.append(img[..., :3].mean(-1))
    return np.stack(out)


def aov_geometry(mi, scene: dict, *, spp: int = 64):
    """Per-pixel normals and mask from Mitsuba's ``aov`` integrator (``nn:sh_normal``).

    Parameters
    ----------
    mi : module
        Mitsuba, with its variant set.
    scene : dict
        From :func:`scene_dict` (its integrator and sampler are replaced).
    spp : int
        Samples per pixel (stratified: a square number is best).

    Returns
    -------
    normals : numpy.ndarray, shape (H, W, 3)
        The footprint's mean shading normal, normalised (zeros off the mask).
    mask : numpy.ndarray, shape (H, W) bool
        Pixels whose mean normal is at least ``MIXED_PIXEL_NORM`` long (wholly on the surface,
        on no occlusion edge).
    """
    sc = dict(scene, integrator={"type": "aov", "aovs": "nn:sh_normal"})
    sc["sensor"] = dict(sc["sensor"], sampler={"type": "stratified", "sample_count": int(spp),
                                               "jitter": True})
    a = np.array(mi.render(mi.load_dict(sc), spp=int(spp)), dtype=np.float64)[..., -3:]
    norm = np.linalg.norm(a, axis=-1)
    mask = norm >= MIXED_PIXEL_NORM
    return np.where(mask[..., None], a / np.maximum(norm, 1e-12)[..., None], 0.0), mask


def bump_height(x, y, bumps=BUMPS):
    """Height and gradient ``(z, dz/dx, dz/dy)`` of the mesh's field of Gaussian bumps.

    Parameters
    ----------
    x, y : numpy.ndarray
        Coordinates (library frame).
    bumps : sequence of (x0, y0, height, width)
        The bumps.

    Returns
    -------
    tuple of numpy.ndarray
        ``z``, ``dz/dx``, ``dz/dy``, each shaped like ``x``.
    """
    z = np.zeros_like(x, dtype=np.float64)
    zx, zy = np.zeros_like(z), np.zeros_like(z)
    for x0, y0, a, s in bumps:
        g = a * np.exp(-((x - x0) ** 2 + (y - y0) ** 2) / (2 * s * s))
        z += g
        zx -= g * (x - x0) / (s * s)
        zy -= g * (y - y0) / (s * s)
    return z, zx, zy


def write_bump_mesh(path: str | Path, *, extent: float = 2.2, resolution: int = 361) -> Path:
    """Write the bump field as a binary PLY with its analytic vertex normals.

    Parameters
    ----------
    path : str or pathlib.Path
        The file to write.
    extent : float
        Half the side of the square the mesh covers (beyond the camera's view).
    resolution : int
        Vertices per side.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    t = np.linspace(-extent, extent, resolution)
    x, y = np.meshgrid(t, t)
    z, zx, zy = bump_height(x, y)
    n = np.stack([-zx, -zy, np.ones_like(z)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    verts = np.concatenate([np.stack([x, y, z], -1), n], -1).reshape(-1, 6).astype("<f4")
    i = np.arange(resolution * resolution).reshape(resolution, resolution)
    a, b, c, d = i[:-1, :-1], i[:-1, 1:], i[1:, :-1], i[1:, 1:]
    tris = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3),
                           np.stack([a, d, c], -1).reshape(-1, 3)])  # counter-clockwise from +z
    faces = np.zeros(len(tris), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"], faces["i"] = 3, tris
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(verts)}\n"
              + "".join(f"property float {p}\n" for p in ("x", "y", "z", "nx", "ny", "nz"))
              + f"element face {len(tris)}\nproperty list uchar int vertex_indices\nend_header\n")
    path = Path(path)
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(verts.tobytes())
        f.write(faces.tobytes())
    return path


def render_case(scene: str, material: str, lights: np.ndarray, *, size: int = 128,
                spp: int = 64, seed: int = 0, max_depth: int = 8, sampler: str = "stratified",
                workdir: str | Path | None = None) -> dict:
    """Render one scene in one material under ``lights``, with its exact geometry.

    Parameters
    ----------
    scene : {"sphere", "mesh", "mesh-direct"}
        What to render (module docstring); ``"mesh-direct"`` is the mesh with direct light only
        (cast shadows, no interreflection).
    material : str
        See :func:`bsdf`.
    lights : numpy.ndarray, shape (K, 3)
        Unit directions toward the lights, library frame.
    size : int
        Image side in pixels.
    spp : int
        Samples per pixel.
    seed : int
        Seed of the first image.
    max_depth : int
        Path length of the path tracer (the sphere is convex: direct light only).
    sampler : str
        Mitsuba sampler type (stratified: ``spp`` is best a square number).
    workdir : str or pathlib.Path, optional
        Where the mesh file goes (a temporary folder by default).

    Returns
    -------
    dict
        ``images`` (K, H, W), ``light_directions`` (K, 3), ``mask`` (H, W), ``normals``
        (H, W, 3), ``K`` (3, 3), ``render_s``.

    Raises
    ------
    ValueError
        ``scene`` is unknown.
    """
    mi = load_mitsuba()
    shape = (size, size)
    K = intrinsics(size, size)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        if scene == "sphere":
            shapes = {"obj": {"type": "sphere", "center": list(SPHERE[0]), "radius": SPHERE[1],
                              "bsdf": bsdf(material)}}
            integ = {"type": "path", "max_depth": 2}
        elif scene in ("mesh", "mesh-direct"):
            ply = write_bump_mesh(Path(tmp) / "bumps.ply")
            shapes = {"obj": {"type": "ply", "filename": str(ply), "face_normals": False,
                              "bsdf": bsdf(material)}}
            integ = {"type": "path", "max_depth": 2 if scene == "mesh-direct" else int(max_depth)}
        else:
            raise ValueError(f"scene must be 'sphere', 'mesh' or 'mesh-direct', got {scene!r}")
        sd = scene_dict(mi, shapes, shape, spp=spp, integrator=integ, sampler=sampler)
        images = render_images(mi, sd, lights, spp=spp, seed=seed)
        if scene == "sphere":
            normals, mask = sphere_geometry(K, shape)
        else:
            normals, mask = aov_geometry(mi, sd)
    return dict(images=images, light_directions=np.asarray(lights, float), mask=mask,
                normals=normals, K=K, render_s=time.perf_counter() - t0)


def angular_errors(est: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Angles (degrees) between estimated and true normals inside ``mask``.

    Parameters
    ----------
    est, gt : numpy.ndarray, shape (H, W, 3)
        Normals (``est`` need not be unit; an invalid zero normal counts as 90 degrees).
    mask : numpy.ndarray, shape (H, W) bool
        Pixels to compare.

    Returns
    -------
    numpy.ndarray, shape (M,)
        Degrees.
    """
    e = est[mask]
    e = e / np.maximum(np.linalg.norm(e, axis=-1, keepdims=True), 1e-12)
    return np.degrees(np.arccos(np.clip(np.sum(e * gt[mask], -1), -1, 1)))


def solver_settings(material: str) -> dict[str, dict]:
    """The library's photometric-stereo settings evaluated on ``material``.

    Parameters
    ----------
    material : str
        See :func:`bsdf`.

    Returns
    -------
    dict
        Name -> keyword arguments of ``sfs.photometric_stereo`` (besides ``K``).
    """
    out = {"robust-lambert": dict(method="robust")}
    if material == "plastic":
        out["wolff"] = dict(model="wolff", method="model")
        out["wolff-fit-n"] = dict(model="wolff", method="model", fit=("n",))
    elif material.startswith("roughplastic"):
        out["wolff-ggx-fit-n-roughness"] = dict(model="wolff-ggx", method="model",
                                                fit=("n", "roughness"))
    from sfs.bench.ps import real_model_options

    # the settings of every real capture (the images carry no ambient offset)
    out["real-recipe"] = {k: v for k, v in real_model_options(None).items() if k != "K"}
    return out


def evaluate(case: dict, material: str, stride: int = 1) -> dict[str, dict]:
    """Photometric stereo on a rendered case, with each of :func:`solver_settings`.

    Parameters
    ----------
    case : dict
        From :func:`render_case`.
    material : str
        Its material.
    stride : int
        Solve every ``stride``-th row and column of the mask only (the model fits' cost).

    Returns
    -------
    dict
        Setting name -> ``mean_deg``, ``median_deg``, ``p90_deg``, ``valid_fraction``,
        ``params``, ``at_bound``, ``time_s``.
    """
    from sfs.photometric_stereo import photometric_stereo

    mask = case["mask"].copy()
    mask[np.arange(mask.shape[0]) % stride != 0] = False
    mask[:, np.arange(mask.shape[1]) % stride != 0] = False
    rows = {}
    for name, kw in solver_settings(material).items():
        extra = {} if kw.get("method") == "robust" else {"K": case["K"]}
        t0 = time.perf_counter()
        res = photometric_stereo(case["images"], case["light_directions"], mask, **kw, **extra)
        dt = time.perf_counter() - t0
        err = angular_errors(res.normals, case["normals"], mask)
        rows[name] = dict(mean_deg=float(err.mean()), median_deg=float(np.median(err)),
                          p90_deg=float(np.percentile(err, 90)), pixels=int(mask.sum()),
                          valid_fraction=float(res.valid[mask].mean()),
                          params={k: float(v) for k, v in dict(res.params).items()
                                  if np.ndim(v) == 0},
                          at_bound=list(getattr(res, "at_bound", ()) or ()), time_s=dt)
    return rows


def main(argv: list[str] | None = None) -> int:
    """Render the full set into a folder, evaluate it, write the JSON and print a table.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="folder for the .npz files (default: a temp)")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--lights", type=int, default=24)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--scenes", default="sphere,mesh")
    ap.add_argument("--materials", default=",".join(MATERIALS))
    ap.add_argument("--stride", type=int, default=1, help="solve every stride-th pixel")
    ap.add_argument("--json", default=None, help="output JSON (default results/mitsuba_ps.json)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _meta import metadata, write_json

    from datasets_synth import hemisphere

    lights = hemisphere(args.lights).directions
    out = Path(args.out or tempfile.mkdtemp(prefix="mitsuba_ps_"))
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for scene in args.scenes.split(","):
        for material in args.materials.split(","):
            case = render_case(scene, material, lights, size=args.size, spp=args.spp)
            np.savez_compressed(out / f"{scene}_{material}.npz",
                                **{k: v for k, v in case.items() if k != "render_s"})
            for name, r in evaluate(case, material, args.stride).items():
                row = dict(scene=scene, material=material, setting=name,
                           mask_pixels=int(case["mask"].sum()), render_s=case["render_s"], **r)
                rows.append(row)
                print(f"{scene:7s} {material:17s} {name:26s} mean {r['mean_deg']:6.2f} "
                      f"median {r['median_deg']:6.2f}  {r['params']} {r['at_bound']}",
                      flush=True)
    payload = dict(metadata=metadata(), size=args.size, lights=args.lights, spp=args.spp,
                   stride=args.stride, folder=str(out), rows=rows)
    path = write_json("mitsuba_ps", payload, args.json)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
