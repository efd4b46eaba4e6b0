"""The RGB-NIR feature-fusion stereo network (the release's `RAFTStereoFusion`, `net/feature_fusion.py`), NHWC.

Pipeline (Kim and Baek, CVPR 2025, Sec. 4.2): one feature encoder `fnet` for RGB and NIR (NIR repeated to 3
channels) of both views; `fusion` fuses RGB and NIR features of both views in one batch of 2N (so its batch
norms see left and right together); `conv_pyramid` + `cnet` (a context pyramid without stem) make the GRU
state and context from the fused *left* features; one correlation pyramid per volume of the schedule
(fused / NIR / RGB); each iteration runs one full GRU update per volume in schedule order, sharing the hidden
state and the match coordinates, and every update yields a prediction.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from rgbnir_jax.feature_fusion_config import FeatureFusionConfig
from rgbnir_jax.fusion.attention import make_fusion
from rgbnir_jax.models.corr import build_corr_pyramid, lookup_corr
from rgbnir_jax.models.encoders import BasicEncoder, MultiBasicEncoder
from rgbnir_jax.models.layers import conv2d
from rgbnir_jax.models.raft_stereo import ContextZqrConvs, RAFTStereo, normalize_image
from rgbnir_jax.models.residual import ResidualBlock
from rgbnir_jax.models.update import BasicMultiUpdateBlock
from rgbnir_jax.models.upsample import convex_upsample


class ContextPyramid(MultiBasicEncoder):
    """The release's `Pyramid` cnet: `MultiBasicEncoder` heads without the stem and layer1-3.

    (N, h, w, 128) -> per level (finest first) the (hidden, context) head outputs before tanh / relu: the
    1/2**n heads on the input, layer4 then the next heads, layer5 then the coarsest.
    """

    @nn.compact
    def __call__(self, x: jax.Array, *, num_layers: int = 3):
        return self.levels(x, num_layers)


class ConvPyramid(nn.Module):
    """`conv_pyramid`: ResidualBlock(256, 256, instance) then conv3x3 256 -> 128."""

    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x):
        x = ResidualBlock(256, 256, "instance", 1, dtype=self.dtype, name="0")(x)
        return conv2d(128, 3, dtype=self.dtype, name="1")(x)


class RAFTStereoFusion(RAFTStereo):
    """Parameters under the release's names, and the stages of one forward pass (images NHWC, 0..255).

    `fusion_stats` chooses how the fusion's batch norms normalise: "batch" (the release: statistics over all
    2N feature maps, so a sample's result depends on the rest of the batch) or "sample" (per stereo pair;
    identical to "batch" for N = 1).  See `rgbnir_jax.fusion.attention`.
    """

    config: FeatureFusionConfig = FeatureFusionConfig()
    dtype: Any = jnp.float32
    train: bool = False
    fusion_stats: str = "batch"

    def setup(self):
        cfg = self.config
        dims = cfg.hidden_dims
        enc = dict(output_dim=256, norm_fn="instance", downsample=cfg.n_downsample, train=self.train,
                   dtype=self.dtype)
        self.fnet = BasicEncoder(**enc)
        if not cfg.shared_fusion:
            self.fnet_nir = BasicEncoder(**enc)
        self.fusion = make_fusion(cfg.fusion, 256, stats=self.fusion_stats, views=2, dtype=self.dtype,
                                  module_name=None)
        self.conv_pyramid = ConvPyramid(self.dtype)
        self.cnet = ContextPyramid(output_dim=(dims, dims), norm_fn=cfg.context_norm, train=self.train,
                                   dtype=self.dtype)
        self.update_block = BasicMultiUpdateBlock(dims, cfg.n_gru_layers, cfg.n_downsample, self.dtype)
        self.context_zqr_convs = ContextZqrConvs(dims, cfg.n_gru_layers, self.dtype)

    def encode_fusion(self, rgb_left, rgb_right, nir_left, nir_right):
        """Features and the initial GRU state.

        Args: (N, H, W, 3) RGB and (N, H, W, 1) or (N, H, W, 3) NIR images in 0..255.
        Returns `(fmaps, net, inp)`: `fmaps[v] = (left, right)` (N, h, w, 256) for every volume v of the
        schedule, the hidden states per GRU level, and per level the (cz, cr, cq) context biases.
        """
        cfg = self.config
        n = rgb_left.shape[0]
        rep = lambda x: jnp.repeat(x, 3, axis=-1) if x.shape[-1] == 1 else x
        rgb = normalize_image(jnp.concatenate([rep(rgb_left), rep(rgb_right)], 0)).astype(self.dtype)
        nir = normalize_image(jnp.concatenate([rep(nir_left), rep(nir_right)], 0)).astype(self.dtype)
        if cfg.shared_fusion:
            f_rgb, f_nir = jnp.split(self.fnet(jnp.concatenate([rgb, nir], 0)), 2, axis=0)
        else:
            f_rgb, f_nir = self.fnet(rgb), self.fnet_nir(nir)
        fused = self.fusion(f_rgb, f_nir)  # batch [left_0..left_{N-1}, right_0..right_{N-1}]
        levels = self.cnet(self.conv_pyramid(fused[:n]), num_layers=cfg.n_gru_layers)
        net = [jnp.tanh(level[0]) for level in levels]
        inp = self.context_zqr_convs([nn.relu(level[1]) for level in levels])
        all_maps = {"fusion": fused, "nir": f_nir, "rgb": f_rgb}
        fmaps = {v: (all_maps[v][:n], all_maps[v][n:]) for v in cfg.volumes}
        return fmaps, net, inp

    def __call__(self, rgb_left, rgb_right, nir_left, nir_right):
        """Initialisation pass: one update per volume at zero flow; returns the upsampled flow (N, H, W)."""
        fmaps, net, inp = self.encode_fusion(rgb_left, rgb_right, nir_left, nir_right)
        l, r = fmaps[self.config.volumes[0]]
        pyramid = build_corr_pyramid(l, r, self.config.corr_levels)
        n, h, w = l.shape[:3]
        x0 = jnp.broadcast_to(jnp.arange(w, dtype=jnp.float32), (n, h, w))
        corr = lookup_corr(pyramid, x0, self.config.corr_radius).astype(self.dtype)
        net = self.refine(net, inp, corr, jnp.zeros((n, h, w, 2), self.dtype))
        flow = self.delta_flow(net[0])
        return convex_upsample(flow, self.upsample_mask(net[0]), self.config.downsample_factor)


def feature_fusion_forward(model: RAFTStereoFusion, variables, rgb_left, rgb_right, nir_left, nir_right,
                           iters: int, *, all_predictions: bool = False):
    """The release's forward pass as one program: encoders, fusion, correlation, one `lax.scan` over iterations.

    Args:
      model: the module; variables: `{'params': ..., 'batch_stats': ...}`.
      rgb_*: (N, H, W, 3), nir_*: (N, H, W, 1), 0..255, H and W multiples of 2**n_downsample (padded).
      iters: iterations; each runs `len(schedule)` GRU updates (one per volume, in order).
      all_predictions: upsample every update (`predictions`); otherwise only the last.
    Returns:
      `(flow_lowres, flow_up)`: (N, h, w) x-flow after the last update, and the upsampled x-flow,
      (iters * len(schedule), N, H, W) with `all_predictions`, else (N, H, W).  Disparity is -flow.
    """
    cfg = model.config
    apply = lambda method, *args: model.apply(variables, *args, method=method)
    fmaps, net, inp = apply(RAFTStereoFusion.encode_fusion, rgb_left, rgb_right, nir_left, nir_right)
    pyramids = {v: build_corr_pyramid(l, r, cfg.corr_levels) for v, (l, r) in fmaps.items()}
    n, h, w = fmaps[cfg.volumes[0]][0].shape[:3]
    x0 = jnp.broadcast_to(jnp.arange(w, dtype=jnp.float32), (n, h, w))

    def upsample(x1, net0):
        return convex_upsample(x1 - x0, apply(RAFTStereoFusion.upsample_mask, net0), cfg.downsample_factor)

    def step(carry, _):
        net, x1 = carry
        outs = []
        for volume in cfg.schedule:
            x1 = jax.lax.stop_gradient(x1)  # the release detaches coords1 before every GRU update
            corr = lookup_corr(pyramids[volume], x1, cfg.corr_radius).astype(model.dtype)
            flow_x = (x1 - x0).astype(model.dtype)
            flow = jnp.stack([flow_x, jnp.zeros_like(flow_x)], axis=-1)
            net = apply(RAFTStereoFusion.refine, net, inp, corr, flow)
            x1 = x1 + apply(RAFTStereoFusion.delta_flow, net[0])
            if all_predictions:
                outs.append(upsample(x1, net[0]))
        return (net, x1), (jnp.stack(outs) if all_predictions else None)

    (net, x1), ups = jax.lax.scan(step, (net, x0), None, length=iters)
    if all_predictions:
        flow_up = ups.reshape((iters * len(cfg.schedule),) + ups.shape[2:])
    else:
        flow_up = upsample(x1, net[0])
    return x1 - x0, flow_up
