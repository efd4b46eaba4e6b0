"""The paper's RGB-NIR image formation in jnp (reference notes section 5).

Per channel i in {R, G, B, NIR}:  `I_i = eta1 + g_i (eta2 + t_i R_i (E_i + L_i))`, where one exposure t and
gain g are shared by R, G, B and another pair serves NIR, both fixed for one render (`sample_lighting`
draws them, or auto-exposure meters them on the left view); eta2 (before the gain) and eta1 (after it) are
Gaussian; the result is rounded to 8 bits and saturates at 255.  `E` is the ambient irradiance,
`sum_j phi_j max(0, N . L_j) / (1 + k d_j^2)` over point lights, with an optional Phong term; `L` is the
active NIR source on the rig (Lambertian, the same attenuation, a spot cone) and reaches the NIR channel only.
Normals come from the point map back-projected from depth with the intrinsics.

The reflectance R is one per material class (`albedo.material_albedo`, the release's colour per material
index mixed with the image) unless the scene brings its own albedo; the NIR albedo comes from the RGB albedo
by the release's formula `(0.229 max(r,1-r) + 0.587 max(g,1-g) + 0.114 max(b,1-b))^4` (pluggable); the
specular strength is per material.

`render_pair` is the pure, jitted core on arrays (vmap it over a batch); `render_stereo` is the numpy-facing
wrapper on a scene dict.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .albedo import material_albedo, release_nir_albedo
from .lighting import EXPOSURE_MODES, N_MATERIALS, LightingParams, lighting_to_dict, sample_lighting
from .warp import right_disparity_from_left

__all__ = ["render_pair", "render_stereo", "prepare_scene", "point_map", "normals_from_points", "ALBEDO_MODES"]

ALBEDO_MODES = ("material", "image")
_material_albedo = jax.jit(material_albedo, static_argnames=("table_weight", "table_size"))


@jax.jit
def _split_key(key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The lighting draw's key and the noise's: one program (an eager split and unpacking are two)."""
    k_light, k_noise = jax.random.split(key)
    return k_light, k_noise


def point_map(depth: jnp.ndarray, K: jnp.ndarray, origin: jnp.ndarray) -> jnp.ndarray:
    """(H, W, 3) world points of a depth map (H, W) seen by a camera with intrinsics K at `origin` (3,)."""
    h, w = depth.shape
    v, u = jnp.meshgrid(jnp.arange(h, dtype=depth.dtype), jnp.arange(w, dtype=depth.dtype), indexing="ij")
    x = (u - K[0, 2]) / K[0, 0] * depth
    y = (v - K[1, 2]) / K[1, 1] * depth
    return jnp.stack([x, y, depth], axis=-1) + origin


def _one_sided(points: jnp.ndarray, axis: int) -> jnp.ndarray:
    """Derivative along `axis` taking, per pixel, the forward or backward difference with the smaller depth
    step, so that normals next to a depth edge come from the surface they belong to."""
    n = points.shape[axis]
    fwd = jnp.diff(points, axis=axis, append=jnp.take(points, jnp.array([n - 1]), axis=axis))
    bwd = jnp.diff(points, axis=axis, prepend=jnp.take(points, jnp.array([0]), axis=axis))
    edge_f = jnp.arange(n) == n - 1  # the forward difference is zero on the last row / column
    edge_b = jnp.arange(n) == 0
    shape = [1, 1, 1]
    shape[axis] = n
    fwd = jnp.where(edge_f.reshape(shape), bwd, fwd)
    bwd = jnp.where(edge_b.reshape(shape), fwd, bwd)
    use_fwd = jnp.abs(fwd[..., 2:]) <= jnp.abs(bwd[..., 2:])
    return jnp.where(use_fwd, fwd, bwd)


def normals_from_points(points: jnp.ndarray, origin: jnp.ndarray) -> jnp.ndarray:
    """Unit normals (H, W, 3) of a point map, oriented toward the camera at `origin`."""
    du = _one_sided(points, 1)
    dv = _one_sided(points, 0)
    n = jnp.cross(dv, du)
    n = n / (jnp.linalg.norm(n, axis=-1, keepdims=True) + 1e-12)
    facing = jnp.sum(n * (origin - points), axis=-1, keepdims=True)
    return jnp.where(facing < 0, -n, n)


def _shade(points, normals, view, light_pos, k, shin):
    """Lambertian cosine, attenuation and the Phong lobe of one point light: each (H, W)."""
    to_light = light_pos - points
    dist2 = jnp.sum(to_light * to_light, axis=-1)
    l_dir = to_light / (jnp.sqrt(dist2)[..., None] + 1e-12)
    cos = jnp.maximum(jnp.sum(normals * l_dir, axis=-1), 0.0)
    att = 1.0 / (1.0 + k * dist2)
    refl = 2.0 * cos[..., None] * normals - l_dir
    spec = jnp.where(cos > 0, jnp.maximum(jnp.sum(refl * view, axis=-1), 0.0) ** shin, 0.0)
    return cos, att, spec, l_dir


def _irradiance(points, normals, origin, p: LightingParams):
    """Diffuse and specular ambient RGB (H, W, 3), ambient NIR (H, W, 1) and active NIR (H, W, 1) terms."""
    view = origin - points
    view = view / (jnp.linalg.norm(view, axis=-1, keepdims=True) + 1e-12)

    def one(carry, light):
        pos, power, color, nir = light
        cos, att, spec, _ = _shade(points, normals, view, pos, p.attenuation, p.shininess)
        diffuse, specular = (power * att * cos)[..., None], (power * att * spec)[..., None]
        e_rgb, s_rgb, e_nir, s_nir = carry
        return (e_rgb + diffuse * color, s_rgb + specular * color, e_nir + diffuse * nir,
                s_nir + specular * nir), None

    zeros3 = jnp.zeros(points.shape[:2] + (3,), points.dtype)
    zeros1 = jnp.zeros(points.shape[:2] + (1,), points.dtype)
    lights = (p.ambient_pos, p.ambient_power, p.ambient_color, p.ambient_nir)
    (e_rgb, s_rgb, e_nir, s_nir), _ = jax.lax.scan(one, (zeros3, zeros3, zeros1, zeros1), lights)
    cos, att, spec, l_dir = _shade(points, normals, view, p.active_pos, p.attenuation, p.shininess)
    # spot cone: smooth step between the outer and inner cone of the source's axis
    cos_axis = jnp.sum(-l_dir * p.active_dir, axis=-1)
    cone = jnp.clip((cos_axis - p.active_cos_outer) / jnp.maximum(p.active_cos_inner - p.active_cos_outer,
                                                                    1e-6), 0.0, 1.0)
    active = (p.active_power * att * cone)[..., None]
    return e_rgb, s_rgb, e_nir, s_nir, active * cos[..., None], active * spec[..., None]


def _form(key, signal, exposure, gain, p: LightingParams):
    """8-bit image from the exposure-free signal (0..1 per unit exposure): eta1 + g (eta2 + 255 t S)."""
    k1, k2 = jax.random.split(key)
    eta2 = p.noise_pre * jax.random.normal(k2, signal.shape, signal.dtype)
    eta1 = p.noise_post * jax.random.normal(k1, signal.shape, signal.dtype)
    dn = eta1 + gain * (eta2 + 255.0 * exposure * signal)
    return jnp.clip(jnp.round(dn), 0, 255).astype(jnp.uint8)


def _auto_exposure(requested, signal, gain, p: LightingParams):
    auto = jnp.clip(p.ae_target / (gain * jnp.mean(signal) + 1e-9), 1e-3, p.ae_max)
    return jnp.where(requested > 0, requested, auto)


@functools.partial(jax.jit, static_argnames=("nir_albedo_fn",))
def render_pair(key: jax.Array, albedo: jnp.ndarray, depth: jnp.ndarray, material: jnp.ndarray,
                K: jnp.ndarray, baseline: jnp.ndarray, params: LightingParams,
                nir_albedo_fn: Callable[[jnp.ndarray], jnp.ndarray] = release_nir_albedo) -> dict:
    """Render one stereo pair.  Pure jnp; vmap over a leading batch axis for several scenes.

    Args:
      key: PRNG key for the noise.
      albedo: (2, H, W, 3) float RGB albedo of the left and right views, 0..1 (`prepare_scene` builds the
        per-material-class one); the NIR albedo is `nir_albedo_fn(albedo)`.
      depth: (2, H, W) float depth along the optical axis of each view (scene length unit, > 0).
      material: (2, H, W) int material index of each view (selects the specular factor).
      K: (3, 3) intrinsics shared by both views; baseline: () distance to the right camera at (B, 0, 0).
      params: the `LightingParams` (world = left camera frame); exposure > 0 is used as given (fixed),
        0 is auto-exposure.
      nir_albedo_fn: RGB albedo (..., 3) -> NIR albedo (..., 1), both 0..1 (static).

    Returns:
      dict of `rgb` (2, H, W, 3) uint8, `nir` (2, H, W, 1) uint8, `exposure_rgb`, `exposure_nir`,
      `gain_rgb`, `gain_nir` (scalars; auto-exposure is metered on the left view and shared).
    """
    albedo = albedo.astype(jnp.float32)
    depth = depth.astype(jnp.float32)
    K = K.astype(jnp.float32)
    origins = jnp.stack([jnp.zeros(3), jnp.array([1.0, 0.0, 0.0]) * baseline]).astype(jnp.float32)
    mat = jnp.mod(material, N_MATERIALS)

    def view(alb, dep, m, origin):
        pts = point_map(dep, K, origin)
        nrm = normals_from_points(pts, origin)
        e_rgb, s_rgb, e_nir, s_nir, a_nir, a_spec = _irradiance(pts, nrm, origin, params)
        ks = (params.specular * params.material_specular[m])[..., None]
        nir_alb = nir_albedo_fn(alb)
        rgb = alb * e_rgb + ks * s_rgb  # R (E) + specular, no active light in the visible
        nir = nir_alb * (e_nir + a_nir) + ks * (s_nir + a_spec)  # R (E + L) + specular
        return rgb, nir

    rgb_sig, nir_sig = jax.vmap(view)(albedo, depth, mat, origins)
    t_rgb = _auto_exposure(params.exposure_rgb, rgb_sig[0], params.gain_rgb, params)
    t_nir = _auto_exposure(params.exposure_nir, nir_sig[0], params.gain_nir, params)
    k_rgb, k_nir = jax.random.split(key)
    return {
        "rgb": _form(k_rgb, rgb_sig, t_rgb, params.gain_rgb, params),
        "nir": _form(k_nir, nir_sig, t_nir, params.gain_nir, params),
        "exposure_rgb": t_rgb, "exposure_nir": t_nir, "gain_rgb": params.gain_rgb, "gain_nir": params.gain_nir,
    }


def _as_image(name: str, value) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim != 3 or arr.shape[-1] != 3:
        raise ValueError(f"scene[{name!r}] must be (H, W, 3), got shape {arr.shape}")
    if arr.dtype != np.uint8:
        arr = arr.astype(np.float32)
        if not np.all(np.isfinite(arr)) or arr.min() < 0 or arr.max() > 255:
            raise ValueError(f"scene[{name!r}] must hold values in 0..255")
    return arr.astype(np.float32) / 255.0


def prepare_scene(scene: dict, *, albedo: str = "material") -> dict:
    """Validate a scene dict and return float32 albedo (2,H,W,3), depth (2,H,W), material (2,H,W), K, B.

    Albedo (0..1): the scene's own `albedo_left` / `albedo_right` (H, W, 3, 0..255) when it has them (the
    procedural scenes do), else from `rgb_left` / `rgb_right` by `albedo`: "material" (the paper's
    reflectance per material class, built as the release builds it: `albedo.material_albedo`) or "image"
    (the image itself).  The right view's disparity is `scene["disparity_right"]` when present, else it is
    derived from the left one by forward warping with a z-buffer and background filling of the disocclusions
    (`warp.right_disparity_from_left`); the right material likewise (`material_right` or warped).
    Depth is `fx * B / disparity` (disparity clamped to >= 1e-3 px, NaN replaced by the smallest valid).
    """
    if albedo not in ALBEDO_MODES:
        raise ValueError(f"albedo must be one of {ALBEDO_MODES}, got {albedo!r}")
    for name in ("rgb_left", "rgb_right", "disparity_left", "K", "baseline"):
        if name not in scene:
            raise ValueError(f"scene is missing {name!r} (has {sorted(scene)})")
    rgb_l, rgb_r = _as_image("rgb_left", scene["rgb_left"]), _as_image("rgb_right", scene["rgb_right"])
    disp_l = np.asarray(scene["disparity_left"], dtype=np.float32)
    if disp_l.shape != rgb_l.shape[:2] or rgb_r.shape != rgb_l.shape:
        raise ValueError(f"scene shapes disagree: rgb_left {rgb_l.shape}, rgb_right {rgb_r.shape}, "
                         f"disparity_left {disp_l.shape}")
    mat_l = np.asarray(scene.get("material", np.zeros(disp_l.shape)), dtype=np.int32)
    if mat_l.shape != disp_l.shape:
        raise ValueError(f"scene['material'] must be {disp_l.shape}, got {mat_l.shape}")
    if "disparity_right" in scene:
        disp_r = np.asarray(scene["disparity_right"], dtype=np.float32)
        mat_r = np.asarray(scene.get("material_right", mat_l), dtype=np.int32)
    else:
        disp_r, mat_r = right_disparity_from_left(disp_l, mat_l)
    K = np.asarray(scene["K"], dtype=np.float64)
    if K.shape != (3, 3) or K[0, 0] <= 0:
        raise ValueError(f"scene['K'] must be a 3x3 intrinsics matrix with fx > 0, got {K}")
    baseline = float(scene["baseline"])
    if not baseline > 0:
        raise ValueError(f"scene['baseline'] must be positive, got {baseline}")
    disp = np.stack([disp_l, disp_r])
    finite = np.isfinite(disp) & (disp > 0)
    if not finite.any():
        raise ValueError("scene disparity has no positive finite value")
    disp = np.where(finite, disp, disp[finite].min())
    depth = K[0, 0] * baseline / np.maximum(disp, 1e-3)
    material = np.stack([mat_l, mat_r])
    if "albedo_left" in scene or "albedo_right" in scene:
        albedo_views = np.stack([_as_image("albedo_left", scene["albedo_left"]),
                                 _as_image("albedo_right", scene["albedo_right"])])
        if albedo_views.shape[1:] != rgb_l.shape:
            raise ValueError(f"scene albedo {albedo_views.shape[1:]} does not match rgb_left {rgb_l.shape}")
    elif albedo == "material":
        albedo_views = np.asarray(_material_albedo(np.stack([rgb_l, rgb_r]), material))
    else:
        albedo_views = np.stack([rgb_l, rgb_r])
    return {"albedo": albedo_views.astype(np.float32), "depth": depth.astype(np.float32), "material": material,
            "K": K.astype(np.float32), "baseline": np.float32(baseline)}


def render_stereo(key: jax.Array, scene: dict, lighting: str | LightingParams = "day", *,
                  albedo: str = "material", exposure: str = "auto", nir_albedo_fn: Callable = release_nir_albedo,
                  noise: bool = True) -> dict:
    """Render RGB and NIR stereo images of `scene` under `lighting`.

    Args:
      key: a `jax.random` key (lighting, when drawn from a preset, and noise).
      scene: dict with `rgb_left`, `rgb_right` (H, W, 3, uint8 or float 0..255), `disparity_left` (H, W,
        pixels), optional `disparity_right`, `material`, `material_right`, `albedo_left`, `albedo_right`, and
        `K` (3, 3), `baseline` (scene length unit); e.g. `procedural_scene(...)` or a SceneFlow frame.
      lighting: a preset name (see `lighting.PRESETS`) drawn from `key`, or explicit `LightingParams`.
      albedo: "material" (reflectance per material class, the paper and the release) or "image" (the RGB
        image is the albedo); ignored when the scene has `albedo_left` / `albedo_right` (see `prepare_scene`).
      exposure: for a preset, "fixed" (exposure and gain drawn once for the render, the paper's synthetic
        data) or "auto" (auto-exposure metered on the left view); explicit `LightingParams` carry their own.
      nir_albedo_fn: RGB -> NIR albedo; noise: False turns the sensor noise off (preset draws only).

    Returns:
      dict of numpy `rgb_left`, `rgb_right` (H, W, 3) uint8, `nir_left`, `nir_right` (H, W, 1) uint8,
      `exposure_rgb`, `exposure_nir`, `gain_rgb`, `gain_nir` (floats), `lighting` (dict of plain values,
      including `preset`, `albedo` and `exposure_mode`), `disparity_right` (H, W, float32, the one used).
    """
    if exposure not in EXPOSURE_MODES:
        raise ValueError(f"exposure must be one of {EXPOSURE_MODES}, got {exposure!r}")
    prepared = prepare_scene(scene, albedo=albedo)
    k_light, k_noise = _split_key(key)
    if isinstance(lighting, str):
        depth_scale = float(np.median(prepared["depth"][0]))
        params = sample_lighting(k_light, lighting, depth_scale, noise=noise, baseline=prepared["baseline"],
                                 exposure=exposure)
        preset = lighting
    elif isinstance(lighting, LightingParams):
        params, preset = lighting, "custom"
    else:
        raise ValueError(f"lighting must be a preset name or LightingParams, got {type(lighting).__name__}")
    out = render_pair(k_noise, prepared["albedo"], prepared["depth"], prepared["material"], prepared["K"],
                      prepared["baseline"], params, nir_albedo_fn=nir_albedo_fn)
    out = jax.device_get(out)
    info = lighting_to_dict(params)
    auto = float(params.exposure_rgb) <= 0 or float(params.exposure_nir) <= 0
    info.update(preset=preset, exposure_mode="auto" if auto else "fixed",
                albedo="scene" if "albedo_left" in scene else albedo)
    disp_r = prepared["K"][0, 0] * prepared["baseline"] / prepared["depth"][1]
    return {
        "rgb_left": out["rgb"][0], "rgb_right": out["rgb"][1], "nir_left": out["nir"][0],
        "nir_right": out["nir"][1], "exposure_rgb": float(out["exposure_rgb"]),
        "exposure_nir": float(out["exposure_nir"]), "gain_rgb": float(out["gain_rgb"]),
        "gain_nir": float(out["gain_nir"]), "lighting": info, "disparity_right": disp_r.astype(np.float32),
    }
