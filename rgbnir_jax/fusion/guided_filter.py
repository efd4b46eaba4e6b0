"""The guided image filter (He, Sun and Tang, "Guided Image Filtering", ECCV 2010 / TPAMI 2013), jnp, NHWC.

Per window w_k of radius r around pixel k the output is locally linear in the guide I:
`q = mean_k(a) I + mean_k(b)` with `a = cov_k(I, p) / (var_k(I) + eps)` and `b = mean_k(p) - a mean_k(I)`
(TPAMI 2013, Eqs. 5-8).  The image fusion applies it with the NIR image as guide to the HSV-blended RGB.

Borders.  `border="release"` computes every box mean as a zero-padded box sum divided by (2r + 1)^2, as the
release's `GuidedFilter` does (a depthwise conv with padding r), so means within r of the border are pulled
towards 0; this is what parity with the released model needs.  `border="normalized"` divides by the number of
pixels actually inside the window instead (He et al.'s definition), so a constant image stays constant up to
the border.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

BORDERS = ("release", "normalized")


def box_sum(x, radius: int):
    """Sum over the (2r+1) x (2r+1) window around each pixel, zeros outside: (N,H,W,C) -> (N,H,W,C)."""
    k = 2 * radius + 1
    pad = ((0, 0), (radius, radius), (0, 0), (0, 0))
    x = lax.reduce_window(x, 0.0, lax.add, (1, k, 1, 1), (1, 1, 1, 1), pad)
    pad = ((0, 0), (0, 0), (radius, radius), (0, 0))
    return lax.reduce_window(x, 0.0, lax.add, (1, 1, k, 1), (1, 1, 1, 1), pad)


def guided_filter(guide, src, radius: int = 5, eps: float = 1e-6, *, border: str = "release", clip: bool = True):
    """Filter `src` (N,H,W,C) guided by `guide` (N,H,W,1) (both typically in 0..1) -> (N,H,W,C) float32: `radius`
    in pixels, `eps` the regulariser on the guide's variance, `clip` to [0, 1] as the release does."""
    if border not in BORDERS:
        raise ValueError(f"border must be one of {BORDERS}, got {border!r}")
    guide = jnp.asarray(guide, jnp.float32)
    src = jnp.asarray(src, jnp.float32)
    if guide.ndim != 4 or guide.shape[-1] != 1:
        raise ValueError(f"guide must have shape (N, H, W, 1), got {guide.shape}")
    if src.ndim != 4 or src.shape[:3] != guide.shape[:3]:
        raise ValueError(f"src must have shape (N, H, W, C) matching guide {guide.shape[:3]}, got {src.shape}")
    if border == "release":
        count = float((2 * radius + 1) ** 2)
    else:
        count = box_sum(jnp.ones(guide.shape[:3] + (1,), jnp.float32), radius)

    def mean(x):
        return box_sum(x, radius) / count

    mean_i = mean(guide)
    mean_p = mean(src)
    cov_ip = mean(guide * src) - mean_i * mean_p
    var_i = mean(guide * guide) - mean_i * mean_i
    a = cov_ip / (var_i + eps)
    b = mean_p - a * mean_i
    q = mean(a) * guide + mean(b)
    return jnp.clip(q, 0.0, 1.0) if clip else q
