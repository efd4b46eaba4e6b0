"""HSVNet, the paper's learned RGB-NIR image fusion (the release's `net/image_fusion.py`), NHWC.

Kim and Baek, CVPR 2025, Sec. 4.1: a shared `encoder` (BasicEncoder, 1/4 resolution, 256 channels, batch
norm) encodes RGB and NIR (repeated to 3 channels), both mapped to [-1, 1]; bAFF fuses the two feature maps;
`channel_reduction` (two group-norm residual blocks, conv3x3 -> 2, relu) and a sigmoid give two weights per
pixel (each in [0.5, 1)), upsampled x4 bilinearly (`align_corners=False`).  The image's HSV brightness is
replaced by `w0 V + w1 NIR`, converted back to RGB, and the NIR-guided filter (radius 5, eps 1e-6, on 0..1)
removes the blend's halos.  Output 0..255.
"""

from __future__ import annotations

import functools
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from rgbnir_jax.fusion.attention import BAFF
from rgbnir_jax.fusion.color import hsv_to_rgb, rgb_to_hsv
from rgbnir_jax.fusion.guided_filter import guided_filter
from rgbnir_jax.models.encoders import BasicEncoder
from rgbnir_jax.models.layers import conv2d
from rgbnir_jax.models.raft_stereo import normalize_image
from rgbnir_jax.models.residual import ResidualBlock
from rgbnir_jax.padding import pad_images
from rgbnir_jax.validation import parse_compute_dtype

PAD_DIVISOR = 32
GUIDED_RADIUS = 5
GUIDED_EPS = 1e-6


@functools.lru_cache(maxsize=64)
def _half_pixel_matrix(size_out: int, size_in: int) -> np.ndarray:
    """(size_out, size_in) weights of `F.interpolate(..., mode='bilinear', align_corners=False)` along one axis."""
    scale = size_in / size_out
    src = np.maximum((np.arange(size_out) + 0.5) * scale - 0.5, 0.0)  # PyTorch clamps negatives to 0
    lo = np.minimum(np.floor(src).astype(np.int64), size_in - 1)
    hi = np.minimum(lo + 1, size_in - 1)
    frac = (src - lo).astype(np.float32)
    m = np.zeros((size_out, size_in), np.float32)
    np.add.at(m, (np.arange(size_out), lo), 1.0 - frac)
    np.add.at(m, (np.arange(size_out), hi), frac)
    return m


def resize_half_pixel(x: jax.Array, height: int, width: int) -> jax.Array:
    """Bilinear resize of (N, h, w, C) to (N, height, width, C) with PyTorch's `align_corners=False`."""
    mh = jnp.asarray(_half_pixel_matrix(height, x.shape[1]))
    mw = jnp.asarray(_half_pixel_matrix(width, x.shape[2]))
    x = jnp.einsum("oh,nhwc->nowc", mh, x.astype(jnp.float32), precision=jax.lax.Precision.HIGHEST)
    return jnp.einsum("pw,nowc->nopc", mw, x, precision=jax.lax.Precision.HIGHEST)


class ChannelReduction(nn.Module):
    """`channel_reduction`: ResidualBlock(256, 128, group), ResidualBlock(128, 64, group), conv3x3 -> 2, relu."""

    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x):
        x = ResidualBlock(256, 128, "group", dtype=self.dtype, name="0")(x)
        x = ResidualBlock(128, 64, "group", dtype=self.dtype, name="1")(x)
        return nn.relu(conv2d(2, 3, dtype=self.dtype, name="2")(x))


class HSVNet(nn.Module):
    """The image-fusion network; parameters under the release's names (`encoder.*`, `fusion.*`,
    `channel_reduction.*`).

    `fusion_stats`: "batch" normalises the bAFF batch norms over the whole batch (the release: the result
    for one image depends on the others in the batch); "sample" per image (see `rgbnir_jax.fusion.attention`).
    """

    dtype: Any = jnp.float32
    fusion_stats: str = "batch"

    def setup(self):
        self.encoder = BasicEncoder(output_dim=256, norm_fn="batch", downsample=2, dtype=self.dtype)
        self.fusion = BAFF(256, 4, self.fusion_stats, 1, self.dtype)
        self.channel_reduction = ChannelReduction(self.dtype)

    def weights(self, rgb, nir):
        """The two blending weights at full resolution: (N, H, W, 2) float32 in [0.5, 1).

        rgb: (N, H, W, 3), nir: (N, H, W, 1), 0..255, H and W multiples of 4.
        """
        n = rgb.shape[0]
        x = normalize_image(jnp.concatenate([rgb, jnp.repeat(nir, 3, axis=-1)], 0)).astype(self.dtype)
        feats = self.encoder(x)  # batch norm with running statistics: no coupling between the halves
        fused = self.fusion(feats[:n], feats[n:])
        w = jax.nn.sigmoid(self.channel_reduction(fused).astype(jnp.float32))
        return resize_half_pixel(w, rgb.shape[1], rgb.shape[2])

    def __call__(self, rgb, nir):
        return self.weights(rgb, nir)


def hsv_blend(rgb, nir, weights):
    """`V' = w0 V + w1 NIR` in HSV (V on 0..255), back to RGB: (N,H,W,3), (N,H,W,1), (N,H,W,2) -> (N,H,W,3)."""
    hsv = rgb_to_hsv(rgb)
    v = weights[..., :1] * hsv[..., 2:3] + weights[..., 1:2] * nir
    return hsv_to_rgb(jnp.concatenate([hsv[..., :2], v], axis=-1))


def image_fusion_forward(model: HSVNet, variables, rgb, nir, *, border: str = "release",
                         release_crop: bool = True):
    """The whole fusion as one program: pad, weights, HSV blend, NIR-guided filter, crop.

    Args:
      model, variables: the network and `{'params', 'batch_stats'}`.
      rgb: (N, H, W, 3), nir: (N, H, W, 1), float32 0..255, any size.
      border: the guided filter's border handling, "release" (parity) or "normalized".
      release_crop: crop the top-left H x W of the padded result like the release (the default, for
        parity; it shifts the image by the top/left padding when H or W is not a multiple of 32); False
        takes the centred crop that undoes the padding and keeps the result aligned with the inputs.
    Returns:
      (N, H, W, 3) float32 in 0..255.
    """
    n, h, w = rgb.shape[:3]
    padded, pads = pad_images(jnp.concatenate([rgb, jnp.repeat(nir, 3, axis=-1)], 0), PAD_DIVISOR)
    prgb, pnir = padded[:n], padded[n:, ..., :1]
    weights = model.apply(variables, prgb, pnir, method=HSVNet.weights)
    blended = hsv_blend(prgb, pnir, weights)
    out = guided_filter(pnir / 255.0, blended / 255.0, GUIDED_RADIUS, GUIDED_EPS, border=border) * 255.0
    top, left = (0, 0) if release_crop else (pads[0][0], pads[1][0])
    return jnp.clip(out[:, top:top + h, left:left + w], 0.0, 255.0)


def make_image_fusion_fn(*, compute_dtype: Any = "float32", fusion_stats: str = "batch",
                         border: str = "release", release_crop: bool = True):
    """A jitted pure `fn(variables, rgb, nir) -> fused` for callers who hold their own parameters.

    rgb (N, H, W, 3) and nir (N, H, W, 1) float32/uint8 in 0..255 (not validated inside `jit`: use
    `ImageFusionModel.fuse` for checked input).  Returns (N, H, W, 3) float32 in 0..255.
    """
    model = HSVNet(parse_compute_dtype(compute_dtype), fusion_stats)

    @jax.jit
    def fuse_fn(variables, rgb, nir):
        return image_fusion_forward(model, variables, rgb.astype(jnp.float32), nir.astype(jnp.float32),
                                    border=border, release_crop=release_crop)

    return fuse_fn
