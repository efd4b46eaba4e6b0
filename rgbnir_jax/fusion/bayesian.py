"""Bayesian infrared-visible fusion of Zhao et al., as their MATLAB `BayesFusion.m` computes it.

Z. Zhao, S. Xu, C. Zhang, J. Liu and J. Zhang, "Bayesian fusion for infrared and visible images", Signal
Processing 177, 2020; code `Zhaozixiang1228/IVIF-Bayesian-Fusion`, file `BayesFusion.m` (BF below).  Re-derived
in jnp from reading that code (no code copied).  With U the infrared and V the visible image on 0..1
(`im2double`, the repo's `demo.m` line 11-12) and `Y = U - V` (BF 3), the fused image is `X + V` (BF 39), where
X comes from 15 EM iterations (BF 7) of 2 inner steps each (BF 8):

- inner step (BF 24-27): `X = (2 C Y + rho H) / (2 C + 2 D + rho)`; `H = argmin |X - H|^2 + |k1 * H - F1|^2
  + |k2 * H - F2|^2` solved by FFT (`prox_tv`, BF 46-56) with the OTFs of k1 = [1, -1] and k2 = [1; -1] from
  `psf2otf`, which moves the kernel's centre to the origin (-1 at (0, 0), +1 at column W - 1, resp. row H - 1,
  so `K1 H = H(x+1) - H(x)` circularly); `F1 = soft(imfilter(H, k1), lambda / rho)` and likewise F2, where
  `imfilter` correlates with zero padding and puts the centre of the 2-tap kernel on its first tap:
  `imfilter(H, k1)(x) = H(x) - H(x+1)`, with H = 0 past the last column (so the last column is H itself);
  soft threshold `sign(x) max(|x| - t, 0)` (BF 42-44); lambda = 0.5 (BF 5).  (The code's F has the opposite
  sign to its K1 H; this module keeps that, as it must to give the code's result.)
- E-step (BF 31-37): `D = sqrt(2 / tau_b / (X^2 + 1e-6))` (the prior on |X|), `C = sqrt(2 / tau_a /
  (Y - X + 1e-6)^2)` (the prior on |Y - X|), D capped at 2 C, `rho = (C + D) / 2`, then
  `tau_b = mean(1 / (D + 1e-6)) + tau_b / 2` and `tau_a = mean(1 / (C + 1e-6)) + tau_a / 2` (means per image).
- Start (BF 4, 16-19): C = D = 1, rho = 1, H = F1 = F2 = 0, tau_a = tau_b = 1.

X is the one of the last inner step.  Computed in float32 (MATLAB uses double): on the authors' demo pair the
result is within 1e-4 of 0..255 of theirs.  Like the code, a pixel where `Y - X + 1e-6` is exactly 0 would make
C infinite and the result NaN; nothing here guards against that.

The CVPR 2025 paper applies it to RGB-NIR per R, G, B channel, with NIR as the infrared image and the channel
as the visible one: `bayesian_fusion`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rgbnir_jax.contract import check_positive_int
from rgbnir_jax.fusion._classical_io import gray_inputs, restore, rgb_nir_inputs

LAMBDA = 0.5  # BF line 5
EM_ITERS = 15  # BF line 7: MaxIter
INNER_ITERS = 2  # BF line 8: NumIter
_EPS = 1e-6  # BF lines 31, 32, 36, 37


def _otfs(h: int, w: int):
    """rfft2-domain OTFs of k1 = [1, -1] and k2 = [1; -1] as `psf2otf(k, [h, w])` builds them, (h, w // 2 + 1)."""
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :]
    k1 = np.exp(2j * np.pi * fx) - 1.0 + 0.0 * fy  # -1 at the origin, +1 at column w - 1
    k2 = np.exp(2j * np.pi * fy) - 1.0 + 0.0 * fx  # -1 at the origin, +1 at row h - 1
    denom = 1.0 + np.abs(k1) ** 2 + np.abs(k2) ** 2
    return (jnp.asarray(np.conj(k1), jnp.complex64), jnp.asarray(np.conj(k2), jnp.complex64),
            jnp.asarray(denom, jnp.float32))


def _soft(x, t):
    return jnp.sign(x) * jnp.maximum(jnp.abs(x) - t, 0.0)


def _bayes(u, v, lam: float, em_iters: int, inner_iters: int):
    """BayesFusion(u, v) for (N, H, W) float32 images on 0..1 -> (N, H, W) `X + v`, unclipped."""
    h, w = u.shape[1:]
    ck1, ck2, denom = _otfs(h, w)
    y = u - v

    def prox_tv(x, f1, f2):
        spec = jnp.fft.rfft2(x) + ck1 * jnp.fft.rfft2(f1) + ck2 * jnp.fft.rfft2(f2)
        return jnp.fft.irfft2(spec / denom, s=(h, w))

    def inner(_, s):
        c, d, rho, hh, f1, f2, _x = s
        x = (2.0 * c * y + rho * hh) / (2.0 * c + 2.0 * d + rho)
        hh = prox_tv(x, f1, f2)
        # imfilter(H, [1, -1]) and imfilter(H, [1; -1]): H(x) - H(x+1), zero past the last column / row
        d1 = hh - jnp.pad(hh[:, :, 1:], ((0, 0), (0, 0), (0, 1)))
        d2 = hh - jnp.pad(hh[:, 1:, :], ((0, 0), (0, 1), (0, 0)))
        return c, d, rho, hh, _soft(d1, lam / rho), _soft(d2, lam / rho), x

    def em(_, s):
        c, d, rho, hh, f1, f2, x, tau_a, tau_b = s
        c, d, rho, hh, f1, f2, x = jax.lax.fori_loop(0, inner_iters, inner, (c, d, rho, hh, f1, f2, x))
        d = jnp.sqrt(2.0 / tau_b / (x * x + _EPS))
        c = jnp.sqrt(2.0 / tau_a / jnp.square(y - x + _EPS))
        d = jnp.where(d > 2.0 * c, 2.0 * c, d)
        rho = 0.5 * (c + d)
        tau_b = jnp.mean(1.0 / (d + _EPS), axis=(1, 2), keepdims=True) + tau_b / 2.0
        tau_a = jnp.mean(1.0 / (c + _EPS), axis=(1, 2), keepdims=True) + tau_a / 2.0
        return c, d, rho, hh, f1, f2, x, tau_a, tau_b

    ones, zeros = jnp.ones_like(y), jnp.zeros_like(y)
    tau = jnp.ones((y.shape[0], 1, 1), y.dtype)
    state = (ones, ones, ones, zeros, zeros, zeros, zeros, tau, tau)
    x = jax.lax.fori_loop(0, em_iters, em, state)[6]
    return x + v


def _options(lam, em_iters, inner_iters):
    if not (isinstance(lam, (int, float)) and lam >= 0):
        raise ValueError(f"lam must be a number >= 0, got {lam!r}")
    return float(lam), check_positive_int(em_iters, "em_iters"), check_positive_int(inner_iters, "inner_iters")


def bayesian_fusion_gray(infrared, visible, *, lam: float = LAMBDA, em_iters: int = EM_ITERS,
                         inner_iters: int = INNER_ITERS, clip: bool = True):
    """`BayesFusion(im2double(infrared), im2double(visible))` (module doc): (H, W) or (N, H, W) images on 0..255 in,
    the fused image out, float32 in their shape on 0..255.  lam, em_iters, inner_iters: the code's 0.5, 15, 2;
    `clip`: saturate to 0..255 (as writing the code's result to an image does), else `255 (X + V)` as is."""
    lam, em_iters, inner_iters = _options(lam, em_iters, inner_iters)
    u, v, single = gray_inputs(infrared, visible, ("infrared", "visible"))
    out = _bayes(u / 255.0, v / 255.0, lam, em_iters, inner_iters) * 255.0
    return restore(jnp.clip(out, 0.0, 255.0) if clip else out, single)


def bayesian_fusion(rgb, nir, *, lam: float = LAMBDA, em_iters: int = EM_ITERS, inner_iters: int = INNER_ITERS,
                    clip: bool = True):
    """The paper's RGB-NIR use of Zhao et al.: `bayesian_fusion_gray(nir, channel)` for each of R, G, B (each with
    its own tau means); rgb and nir as the `classical` module doc, the fused image in rgb's shape, 0..255."""
    lam, em_iters, inner_iters = _options(lam, em_iters, inner_iters)
    rgb, nir, single = rgb_nir_inputs(rgb, nir)
    n, h, w, _ = rgb.shape
    vis = jnp.moveaxis(rgb, -1, 1).reshape(n * 3, h, w) / 255.0
    ir = jnp.repeat(nir[..., 0], 3, axis=0) / 255.0
    out = jnp.moveaxis(_bayes(ir, vis, lam, em_iters, inner_iters).reshape(n, 3, h, w), 1, -1) * 255.0
    return restore(jnp.clip(out, 0.0, 255.0) if clip else out, single)
