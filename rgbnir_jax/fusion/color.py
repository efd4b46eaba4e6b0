"""Differentiable RGB <-> HSV in jnp, channels last, with the release's conventions (`net/utils.py`).

`rgb_to_hsv` works on any value scale (the release feeds 0..255 RGB, so V comes out in 0..255): H in degrees
[0, 360), S in [0, 1], V = max(R, G, B) on the input's scale.  Release details kept for parity:

- `delta = max - min + 1e-10`; hue `60 (g - b) / delta mod 360` where R is the maximum, `60 (b - r) / delta + 120`
  where G is, `60 (r - g) / delta + 240` where B is; on ties the later case wins (B over G over R), so a grey
  pixel gets H = 240.
- `S = delta / max` where max != 0, else 0 (so a grey, non-black pixel has S = 1e-10 / V, not exactly 0).

Gradients: the quotients use a safe denominator where they are not taken (black pixels for S) and where the
numerator is exactly zero with no spread (grey pixels for H, whose value is then the same constant), so the
gradients are finite everywhere, grey and black pixels included, and the values equal the release's.
"""

from __future__ import annotations

import jax.numpy as jnp

_DELTA_EPS = 1e-10


def rgb_to_hsv(rgb):
    """(..., 3) RGB (any scale, >= 0) -> (..., 3) HSV: H degrees in [0, 360), S in [0, 1], V on the RGB scale."""
    rgb = jnp.asarray(rgb)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    maxc = jnp.max(rgb, axis=-1)
    minc = jnp.min(rgb, axis=-1)
    spread = maxc - minc
    delta = spread + _DELTA_EPS
    # Where max == min every hue numerator below is exactly 0, so dividing by 1 there keeps the release's value
    # (0 / 1e-10 == 0 / 1 == 0) while the gradient stays bounded.
    denom = jnp.where(spread > 0, delta, 1.0)
    h_r = jnp.mod(60.0 * (g - b) / denom, 360.0)
    h_g = jnp.mod(60.0 * (b - r) / denom + 120.0, 360.0)
    h_b = jnp.mod(60.0 * (r - g) / denom + 240.0, 360.0)
    h = jnp.zeros_like(maxc)
    h = jnp.where(maxc == r, h_r, h)
    h = jnp.where(maxc == g, h_g, h)
    h = jnp.where(maxc == b, h_b, h)
    nonzero = maxc != 0
    s = jnp.where(nonzero, delta / jnp.where(nonzero, maxc, 1.0), 0.0)
    return jnp.stack([h, s, maxc], axis=-1)


def hsv_to_rgb(hsv):
    """(..., 3) HSV (H degrees, S in [0, 1], V any scale, linear in it) -> (..., 3) RGB on V's scale, by the sector
    formula C = V S, X = C (1 - |(H / 60) mod 2 - 1|), m = V - C; as in the release, a hue outside [0, 360) falls
    in no sector and gives (m, m, m)."""
    hsv = jnp.asarray(hsv)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    c = v * s
    hp = h / 60.0
    x = c * (1.0 - jnp.abs(jnp.mod(hp, 2.0) - 1.0))
    zero = jnp.zeros_like(c)
    sector = jnp.floor(hp)
    # (r, g, b) before adding m, per sector 0..5.
    table = ((c, x, zero), (x, c, zero), (zero, c, x), (zero, x, c), (x, zero, c), (c, zero, x))
    r, g, b = zero, zero, zero
    for k, (rk, gk, bk) in enumerate(table):
        inside = (sector == k) & (hp >= 0) & (hp < 6)
        r = jnp.where(inside, rk, r)
        g = jnp.where(inside, gk, g)
        b = jnp.where(inside, bk, b)
    m = v - c
    return jnp.stack([r + m, g + m, b + m], axis=-1)
