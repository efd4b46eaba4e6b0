"""Lighting and camera parameters for the renderer, and the presets drawn from a PRNG key.

All positions live in one world frame: the *left camera's* frame (x right, y down, z forward), in the same
length unit as the scene depth (metres for procedural and real scenes, SceneFlow units for SceneFlow).  The
right camera sits at `(baseline, 0, 0)`.  Because both views are lit by the same lights, the two renders agree
photometrically through the disparity (up to noise and the view-dependent specular term).

Units (see reference notes section 5, `I = eta1 + g (eta2 + t R (E + L))`):

- light powers `phi` are relative irradiances; the signal in digital numbers (DN) is `255 t R (E + L)`;
- exposure `t` is relative (1 = the nominal exposure); 0 means auto-exposure (mean signal -> `ae_target`
  of full scale, clipped to `[1e-3, ae_max]`).  The paper holds exposure and gain fixed for each render of
  its synthetic data (`sample_lighting(..., exposure="fixed")`): t is drawn once per render from the
  preset's range, which was set on the two SceneFlow sampler frames (FlyingThings3D 0006, Driving 0400) to
  bracket the exposure auto-exposure meters for the bright presets (day 0.16-0.45 RGB, 0.55-1.9 NIR;
  indoor 0.86-1.6 RGB, NIR at its cap 3) and to sit at the cap for night and dark-indoor, so the brightness
  of a render follows its lights (auto-exposure stays available, `exposure="auto"`);
- `noise_pre` (eta2, before the gain) and `noise_post` (eta1, after the gain) are Gaussian sigmas in DN.

The presets are plausible, not measured: `day` (sun and sky, many far lights, NIR-rich), `night` (a few
weak warm street lamps, some NIR, the active source dominates NIR), `indoor` (LED ceiling lights with
little NIR), `dark-indoor` (one to three very weak lamps), `active-only` and `ambient-only` (diagnosis).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["LightingParams", "PRESETS", "MAX_AMBIENT", "N_MATERIALS", "EXPOSURE_MODES", "FIXED_EXPOSURE",
           "sample_lighting", "lighting_to_dict"]

PRESETS = ("day", "night", "indoor", "dark-indoor", "active-only", "ambient-only")
MAX_AMBIENT = 20  # ambient lights are padded to this count (zero power) so one compilation serves all presets
N_MATERIALS = 64  # the per-material specular table is indexed by material % N_MATERIALS
EXPOSURE_MODES = ("fixed", "auto")


class LightingParams(NamedTuple):
    """Everything the renderer needs besides the scene (a pytree of arrays; `n` = number of ambient lights)."""

    ambient_pos: jnp.ndarray  # (n, 3) world positions
    ambient_power: jnp.ndarray  # (n,) phi_j
    ambient_color: jnp.ndarray  # (n, 3) relative RGB emission, mean 1
    ambient_nir: jnp.ndarray  # (n,) NIR emission relative to the visible
    attenuation: jnp.ndarray  # () k in 1 / (1 + k d^2), per squared length unit
    active_pos: jnp.ndarray  # (3,) active NIR source position
    active_dir: jnp.ndarray  # (3,) unit axis of its cone
    active_power: jnp.ndarray  # () phi_a
    active_cos_inner: jnp.ndarray  # () full power inside this cone (cosine of the half angle)
    active_cos_outer: jnp.ndarray  # () zero outside this cone; -1 and -1 disable the cone
    specular: jnp.ndarray  # () Phong k_s (0 disables)
    shininess: jnp.ndarray  # () Phong exponent
    material_specular: jnp.ndarray  # (N_MATERIALS,) per-material factor on k_s
    exposure_rgb: jnp.ndarray  # () t for R, G, B; 0 = auto
    exposure_nir: jnp.ndarray  # () t for NIR; 0 = auto
    gain_rgb: jnp.ndarray  # () g for R, G, B
    gain_nir: jnp.ndarray  # () g for NIR
    noise_pre: jnp.ndarray  # () sigma of eta2 (DN, before gain)
    noise_post: jnp.ndarray  # () sigma of eta1 (DN, after gain)
    ae_target: jnp.ndarray  # () auto-exposure target, fraction of full scale
    ae_max: jnp.ndarray  # () longest auto exposure


# preset -> (n lights range, power range, distance range in depth scales, nir ratio range,
#            active power, gain range, ae_max, noise_pre, noise_post, colour temperature jitter,
#            fixed exposure ranges t_rgb and t_nir, drawn log-uniformly once per render)
_TABLE = {
    "day": dict(n=(20, 20), power=(0.05, 0.12), dist=(4.0, 12.0), nir=(0.8, 1.2), active=(0.05, 0.15),
                gain=(1.0, 1.0), ae_max=4.0, pre=0.8, post=0.5, warm=0.1, far=True,
                t_rgb=(0.15, 0.45), t_nir=(0.5, 2.0)),
    "night": dict(n=(2, 6), power=(0.01, 0.04), dist=(0.5, 2.0), nir=(0.2, 0.6), active=(0.6, 1.0),
                  gain=(2.0, 6.0), ae_max=1.5, pre=1.5, post=0.8, warm=0.35, far=False,
                  t_rgb=(1.0, 1.5), t_nir=(1.0, 1.5)),
    "indoor": dict(n=(4, 10), power=(0.15, 0.35), dist=(0.4, 1.5), nir=(0.05, 0.2), active=(0.3, 0.6),
                   gain=(1.0, 2.0), ae_max=3.0, pre=1.0, post=0.5, warm=0.15, far=False,
                   t_rgb=(0.8, 1.6), t_nir=(2.0, 3.0)),
    "dark-indoor": dict(n=(1, 3), power=(0.003, 0.01), dist=(0.5, 1.5), nir=(0.05, 0.2), active=(0.6, 1.0),
                        gain=(4.0, 8.0), ae_max=1.5, pre=1.5, post=0.8, warm=0.2, far=False,
                        t_rgb=(1.0, 1.5), t_nir=(1.0, 1.5)),
}
_TABLE["active-only"] = dict(_TABLE["indoor"], power=(0.0, 0.0), active=(0.6, 1.0))
_TABLE["ambient-only"] = dict(_TABLE["indoor"], active=(0.0, 0.0))
FIXED_EXPOSURE = {name: {"rgb": row["t_rgb"], "nir": row["t_nir"]} for name, row in _TABLE.items()}


def sample_lighting(key: jax.Array, preset: str = "day", depth_scale: float = 1.0, *,
                    n_ambient: int | None = None, specular: float | None = None,
                    noise: bool = True, max_ambient: int = MAX_AMBIENT,
                    baseline: float = 0.1, exposure: str = "auto") -> LightingParams:
    """Draw a lighting set-up of `preset` from `key`.

    Args:
      key: a `jax.random` key.
      preset: one of `PRESETS`.
      depth_scale: typical scene depth (e.g. the median), in the scene's length unit; light distances and
        the attenuation constant scale with it so that any scene unit works.
      n_ambient: force this many ambient lights (else drawn from the preset's range).
      specular: Phong k_s (default: drawn in 0..0.3).
      noise: False sets both noise sigmas to zero (for deterministic tests).
      max_ambient: pad the light arrays to at least this count with zero-power lights.
      baseline: the stereo baseline (scene length unit); the active source sits at (B/2, -B/4, 0).
      exposure: "auto" (exposures 0: metered on the left view by the renderer) or "fixed" (the paper's
        synthetic data: exposure and gain held for the render, t drawn log-uniformly from the preset's
        `FIXED_EXPOSURE` range, whatever the scene's brightness, so a dark render stays dark).
    """
    if preset not in _TABLE:
        raise ValueError(f"preset must be one of {PRESETS}, got {preset!r}")
    if exposure not in EXPOSURE_MODES:
        raise ValueError(f"exposure must be one of {EXPOSURE_MODES}, got {exposure!r}")
    if not np.isfinite(depth_scale) or depth_scale <= 0:
        raise ValueError(f"depth_scale must be a positive finite number, got {depth_scale}")
    p = _TABLE[preset]
    rng = np.random.default_rng(_key_seed(key))
    n = int(n_ambient) if n_ambient is not None else int(rng.integers(p["n"][0], p["n"][1] + 1))
    size = max(n, int(max_ambient))
    D = float(depth_scale)
    centre = np.array([0.0, 0.0, D])
    # light directions: the upper half space (y < 0 is up in camera coordinates), in front of the rig
    direction = rng.normal(size=(n, 3))
    direction[:, 1] = -np.abs(direction[:, 1]) - 0.3
    direction[:, 2] = np.abs(direction[:, 2]) * (0.3 if p["far"] else 1.0) - (0.2 if p["far"] else 0.5)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    # near lights hang between the rig and the scene so that surfaces facing the camera are lit
    anchor = centre if p["far"] else np.array([0.0, 0.0, 0.4 * D])
    pos = anchor + direction * rng.uniform(*p["dist"], size=(n, 1)) * D
    power = rng.uniform(*p["power"], size=n)
    if p["far"]:  # compensate the attenuation of far lights so the day preset stays bright
        power *= 1.0 + 0.5 * (np.linalg.norm(pos - centre, axis=1) / D) ** 2
    warm = rng.uniform(-p["warm"], p["warm"], size=(n, 1))
    color = np.clip(np.concatenate([1 + warm, np.ones_like(warm), 1 - warm], axis=1), 0.05, None)
    color /= color.mean(axis=1, keepdims=True)
    nir = rng.uniform(*p["nir"], size=n)
    pad = size - n
    pos = np.concatenate([pos, np.tile(centre, (pad, 1))])
    power = np.concatenate([power, np.zeros(pad)])
    color = np.concatenate([color, np.ones((pad, 3))])
    nir = np.concatenate([nir, np.zeros(pad)])
    # the active source: fixed on the rig, half way between the cameras and a little above, looking ahead
    active_pos = np.array([0.5 * baseline, -0.25 * baseline, 0.0])
    active_dir = np.array([0.0, 0.0, 1.0])
    half = np.deg2rad(rng.uniform(30.0, 45.0))
    f32 = lambda x: jax.device_put(np.asarray(x, dtype=np.float32))  # noqa: E731 -- a copy: no program per shape
    params = LightingParams(
        ambient_pos=f32(pos), ambient_power=f32(power), ambient_color=f32(color), ambient_nir=f32(nir),
        attenuation=f32(0.05 / D**2), active_pos=f32(active_pos), active_dir=f32(active_dir),
        active_power=f32(rng.uniform(*p["active"])), active_cos_inner=f32(np.cos(0.7 * half)),
        active_cos_outer=f32(np.cos(half)),
        specular=f32(rng.uniform(0.0, 0.3) if specular is None else specular),
        shininess=f32(rng.uniform(8.0, 64.0)),
        material_specular=f32(rng.uniform(0.0, 1.0, size=N_MATERIALS)),
        exposure_rgb=f32(0.0), exposure_nir=f32(0.0),
        gain_rgb=f32(rng.uniform(*p["gain"])), gain_nir=f32(rng.uniform(*p["gain"])),
        noise_pre=f32(p["pre"] if noise else 0.0), noise_post=f32(p["post"] if noise else 0.0),
        ae_target=f32(0.35), ae_max=f32(p["ae_max"]),
    )
    if exposure == "fixed":  # drawn last, so the other draws are the same in both modes
        t_rgb, t_nir = (np.exp(rng.uniform(*np.log(p[name]))) for name in ("t_rgb", "t_nir"))
        params = params._replace(exposure_rgb=f32(t_rgb), exposure_nir=f32(t_nir))
    return params


def _key_seed(key) -> np.ndarray:
    """Integer seed material of a jax PRNG key (typed or raw uint32) or a plain int."""
    if isinstance(key, (int, np.integer)):
        return np.array([int(key)], dtype=np.uint64)
    try:
        data = jax.random.key_data(key)
    except (TypeError, ValueError):
        data = key
    return np.asarray(data).astype(np.uint64).ravel()


def lighting_to_dict(params: LightingParams) -> dict:
    """Plain python / numpy values of `params` (for HDF5 attributes and reports)."""
    out = {}
    for name, value in params._asdict().items():
        arr = np.asarray(value)
        out[name] = arr.item() if arr.ndim == 0 else arr.astype(np.float64)
    return out
