"""A camera path through one static procedural scene: the stereo rig moved along a sequence of poses.

`procedural_scene` describes its scene as planar layers in the *reference* left camera's image coordinates
(`procedural.py`): layer i has disparity `d(x, y) = a + b x + c y` at baseline B, which is the 3-D plane
`n . P = f B` with `n = (b f, c f, a + b cx + c cy)` in the reference camera frame (fx = fy = f; P in the
scene's length unit).  Its shape and texture are functions of the reference pixel `(x, y)` the surface
point projects to.  That makes the scene a real 3-D world that any pinhole camera can look at: for each
pixel of a camera at centre `C` with world-to-camera rotation `R`, the ray `C + s R^T K^-1 (u, v, 1)` meets
each plane at `s = (f B - n . C) / (n . R^T K^-1 (u, v, 1))` (s is also the depth along that camera's
optical axis); the nearest hit with `s > 0` that falls inside its layer (tested at its reference pixel)
wins, and takes that layer's texture there.  A ray that meets no layer (beyond the background plane's
horizon) sees a far, uniform "sky".  At the identity pose the left view is `procedural_scene`'s left
image and disparity, exactly.

`orbit_path` makes the poses: the left camera on an arc around a point on the reference optical axis,
turned toward it, so consecutive views overlap and their baselines triangulate.  `render_path` renders
RGB and NIR stereo pairs along the path with `render.render_pair` (unchanged): one lighting draw for the
whole path, its ambient lights fixed in the world (moved into each view's frame), the active NIR source
on the rig (it moves with the cameras), exposure and gain held (`exposure="fixed"`), new noise per view.

The world frame is the reference left camera's (x right, y down, z forward).
"""

from __future__ import annotations

import jax
import numpy as np

from .lighting import sample_lighting
from .procedural import _inside, _layer_params, _texture
from .render import render_pair

__all__ = ["orbit_path", "render_layers", "path_scene", "render_path"]


def orbit_path(n_views: int, target_depth: float, *, span_deg: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Poses of the left camera on a horizontal arc around `(0, 0, target_depth)`, looking at it.

    Args:
      n_views: number of poses (>= 1); span_deg: the arc's total angle in degrees, centred on the identity.
      target_depth: distance of the looked-at point along the reference optical axis (scene unit, > 0).
    Returns:
      `rotations` (n, 3, 3) world-to-camera, `centres` (n, 3) camera centres in the world (scene unit).
    """
    if int(n_views) < 1:
        raise ValueError(f"n_views must be >= 1, got {n_views}")
    if not target_depth > 0:
        raise ValueError(f"target_depth must be positive, got {target_depth}")
    angles = np.deg2rad(np.linspace(-span_deg / 2, span_deg / 2, int(n_views))) if n_views > 1 else np.zeros(1)
    target = np.array([0.0, 0.0, float(target_depth)])
    rotations, centres = [], []
    for theta in angles:
        cam_to_world = np.array([[np.cos(theta), 0.0, np.sin(theta)], [0.0, 1.0, 0.0],
                                 [-np.sin(theta), 0.0, np.cos(theta)]])  # rotation about the y (down) axis
        centres.append(target - cam_to_world @ np.array([0.0, 0.0, float(target_depth)]))
        rotations.append(cam_to_world.T)
    return np.stack(rotations), np.stack(centres)


def render_layers(layers: list[dict], K: np.ndarray, baseline: float, rotation: np.ndarray, centre: np.ndarray,
                  height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast the planar layers into a camera at `centre` (3,) with world-to-camera `rotation` (3, 3).

    Returns `albedo` (H, W, 3) float 0..1, `depth` (H, W) float (scene unit, along this camera's optical
    axis, > 0) and `material` (H, W) int32 (layer index; sky pixels are 0).
    """
    f, cx, cy = float(K[0, 0]), float(K[0, 2]), float(K[1, 2])
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    rays = np.stack([(u - cx) / f, (v - cy) / f, np.ones_like(u)], axis=-1) @ np.asarray(rotation)  # R^T p
    centre = np.asarray(centre, dtype=np.float64)
    best = np.full((height, width), np.inf)
    albedo = np.zeros((height, width, 3))
    material = np.zeros((height, width), dtype=np.int32)
    for index, layer in enumerate(layers):
        normal = np.array([layer["b"] * f, layer["c"] * f, layer["a"] + layer["b"] * cx + layer["c"] * cy])
        denom = rays @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (f * baseline - normal @ centre) / denom
        points = centre + np.where(np.isfinite(s), s, 0.0)[..., None] * rays
        z = points[..., 2]
        ok = np.isfinite(s) & (s > 1e-9) & (z > 1e-9)
        safe_z = np.where(ok, z, 1.0)
        x_ref, y_ref = f * points[..., 0] / safe_z + cx, f * points[..., 1] / safe_z + cy
        hit = ok & _inside(layer, x_ref, y_ref) & (s < best)
        best = np.where(hit, s, best)
        albedo = np.where(hit[..., None], _texture(layer, x_ref, y_ref), albedo)
        material = np.where(hit, index, material)
    sky = ~np.isfinite(best)
    if sky.any():
        far = 4.0 * (best[~sky].max() if (~sky).any() else f * baseline)
        best = np.where(sky, far, best)
        albedo = np.where(sky[..., None], layers[0]["color"], albedo)
    return albedo, best, material


def path_scene(seed: int, height: int, width: int, *, n_objects: int | None = None) -> dict:
    """The layers, intrinsics and baseline of `procedural_scene(seed, height, width)` (same draws)."""
    if int(height) < 8 or int(width) < 8:
        raise ValueError(f"height and width must be at least 8, got {height}x{width}")
    rng = np.random.default_rng(int(seed))
    if n_objects is None:
        n_objects = int(rng.integers(2, 6))
    layers = _layer_params(rng, int(height), int(width), int(n_objects))
    fx = float(width)
    K = np.array([[fx, 0.0, (width - 1) / 2.0], [0.0, fx, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    return {"layers": layers, "K": K, "baseline": 0.1, "height": int(height), "width": int(width)}


def render_path(key: jax.Array, seed: int, height: int, width: int, lighting: str = "day", *, n_views: int = 10,
                span_deg: float = 20.0, noise: bool = True) -> dict:
    """Render the rig along `orbit_path` through the procedural scene `seed` under the preset `lighting`.

    Returns a dict with `frames` (list of n dicts: `rgb_left`, `rgb_right` (H, W, 3) uint8, `nir_left`,
    `nir_right` (H, W, 1) uint8), `rotations` (n, 3, 3) world-to-camera and `centres` (n, 3) of the left
    camera (scene unit, metres), `K` (3, 3), `baseline` (metres), `target_depth`, `lighting` (preset name).
    """
    scene = path_scene(seed, height, width)
    K, baseline, layers = scene["K"], scene["baseline"], scene["layers"]
    _, ref_depth, _ = render_layers(layers, K, baseline, np.eye(3), np.zeros(3), height, width)
    target = float(np.median(ref_depth))
    rotations, centres = orbit_path(n_views, target, span_deg=span_deg)
    k_light, k_noise = jax.random.split(key)
    params = sample_lighting(k_light, lighting, target, noise=noise, baseline=baseline, exposure="fixed")
    ambient = np.asarray(params.ambient_pos, dtype=np.float64)
    right_offset = np.array([baseline, 0.0, 0.0])
    frames = []
    for view, (rot, centre) in enumerate(zip(rotations, centres)):
        views = [render_layers(layers, K, baseline, rot, c, height, width)
                 for c in (centre, centre + rot.T @ right_offset)]
        moved = params._replace(ambient_pos=((ambient - centre) @ rot.T).astype(np.float32))  # world -> rig
        out = jax.device_get(render_pair(
            jax.random.fold_in(k_noise, view), np.stack([v[0] for v in views]).astype(np.float32),
            np.stack([v[1] for v in views]).astype(np.float32), np.stack([v[2] for v in views]),
            K.astype(np.float32), np.float32(baseline), moved))
        frames.append({"rgb_left": np.asarray(out["rgb"][0]), "rgb_right": np.asarray(out["rgb"][1]),
                       "nir_left": np.asarray(out["nir"][0]), "nir_right": np.asarray(out["nir"][1])})
    return {"frames": frames, "rotations": rotations, "centres": centres, "K": K, "baseline": baseline,
            "target_depth": target, "lighting": lighting}
