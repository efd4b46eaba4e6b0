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
horizon) sees a far, uniform "sky".  At the identity pose (and `detail=0`) the left view is
`procedural_scene`'s left image and disparity (up to rounding at the checker edges).

The procedural textures are smooth (sinusoids and a coarse checker), on which SIFT finds few keypoints, so
`detail` > 0 multiplies each layer's albedo by `1 + detail * n(x, y)`, with `n` a fixed, zero-mean value
noise (two octaves, 3 and 8 reference pixels per cell, values hashed from the cell's integer coordinates
and the layer index) of the reference coordinates: like the texture, it is painted on the surface, so every
view sees the same pattern, and the scene stays one static scene.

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
from .procedural import _inside, _texture, scene_layers
from .render import render_pair

__all__ = ["orbit_path", "render_layers", "value_noise", "path_scene", "render_path"]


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


def _hash01(ix: np.ndarray, iy: np.ndarray, salt: int) -> np.ndarray:
    """A deterministic value in [0, 1) per integer cell (ix, iy) and `salt` (an integer hash, no state)."""
    h = (ix.astype(np.int64) * 73856093) ^ (iy.astype(np.int64) * 19349663) ^ (int(salt) * 83492791)
    h = (h.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(40)
    return h.astype(np.float64) / float(1 << 24)


def value_noise(x: np.ndarray, y: np.ndarray, salt: int) -> np.ndarray:
    """Zero-mean value noise in about [-1, 1] of surface coordinates (reference pixels), two octaves."""
    out = np.zeros(np.broadcast(x, y).shape)
    for cell, weight in ((3.0, 0.6), (8.0, 0.4)):
        gx, gy = x / cell, y / cell
        x0, y0 = np.floor(gx), np.floor(gy)
        fx, fy = gx - x0, gy - y0
        fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)  # smoothstep between the cell corners
        corner = lambda dx, dy: _hash01(x0 + dx, y0 + dy, salt * 7 + int(cell))  # noqa: E731
        top = corner(0, 0) * (1 - fx) + corner(1, 0) * fx
        bottom = corner(0, 1) * (1 - fx) + corner(1, 1) * fx
        out += weight * (2.0 * (top * (1 - fy) + bottom * fy) - 1.0)
    return out


def render_layers(layers: list[dict], K: np.ndarray, baseline: float, rotation: np.ndarray, centre: np.ndarray,
                  height: int, width: int, *, detail: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast the planar layers into a camera at `centre` (3,) with world-to-camera `rotation` (3, 3).

    Returns `albedo` (H, W, 3) float 0..1, `depth` (H, W) float (scene unit, along this camera's optical
    axis, > 0) and `material` (H, W) int32 (layer index; sky pixels are 0).  `detail`: the value-noise
    strength painted on the surfaces (module doc; 0 = the procedural texture alone).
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
        texture = _texture(layer, x_ref, y_ref)
        if detail:
            texture = np.clip(texture * (1.0 + detail * value_noise(x_ref, y_ref, index))[..., None], 0.0, 1.0)
        albedo = np.where(hit[..., None], texture, albedo)
        material = np.where(hit, index, material)
    sky = ~np.isfinite(best)
    if sky.any():
        far = 4.0 * (best[~sky].max() if (~sky).any() else f * baseline)
        best = np.where(sky, far, best)
        albedo = np.where(sky[..., None], layers[0]["color"], albedo)
    return albedo, best, material


def path_scene(seed: int, height: int, width: int, *, n_objects: int | None = None) -> dict:
    """The layers, intrinsics and baseline of `procedural_scene(seed, height, width)` (same draws)."""
    layers, K, baseline = scene_layers(seed, height, width, n_objects=n_objects)
    return {"layers": layers, "K": K, "baseline": baseline, "height": int(height), "width": int(width)}


def render_path(key: jax.Array, seed: int, height: int, width: int, lighting: str = "day", *, n_views: int = 10,
                span_deg: float = 20.0, detail: float = 0.4, noise: bool = True) -> dict:
    """Render the rig along `orbit_path` through the procedural scene `seed` under the preset `lighting`.

    Returns a dict with `frames` (list of n dicts: `rgb_left`, `rgb_right` (H, W, 3) uint8, `nir_left`,
    `nir_right` (H, W, 1) uint8), `rotations` (n, 3, 3) world-to-camera and `centres` (n, 3) of the left
    camera (scene unit, metres), `K` (3, 3), `baseline` (metres), `target_depth`, `lighting` (preset name).
    `span_deg`: the arc (`orbit_path`); `detail`: surface value noise (`render_layers`); `noise`: sensor noise.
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
        views = [render_layers(layers, K, baseline, rot, c, height, width, detail=detail)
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
