"""RAFT-Stereo (Lipson et al. 2021) as a flax module plus the pure, scanned forward pass.

The module holds the parameters under the reference's names and exposes the pieces of one forward pass
as methods (`encode`, `refine`, `delta_flow`, `upsample_mask`); `raft_stereo_forward` strings them
together with the refinement iterations in one `jax.lax.scan`, so a whole inference is one jitted program.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from rgbnir_jax.config import RAFTStereoConfig
from rgbnir_jax.models.corr import build_corr_pyramid, lookup_corr
from rgbnir_jax.models.encoders import BasicEncoder, MultiBasicEncoder
from rgbnir_jax.models.layers import conv2d
from rgbnir_jax.models.residual import ResidualBlock
from rgbnir_jax.models.update import BasicMultiUpdateBlock
from rgbnir_jax.models.upsample import convex_upsample


class ContextZqrConvs(nn.Module):
    """`context_zqr_convs.{i}`: conv3x3 turning each level's context into its GRU's (cz, cr, cq) biases."""

    hidden_dims: tuple[int, ...]
    n_gru_layers: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, inp_list):
        out = []
        for i, x in enumerate(inp_list[: self.n_gru_layers]):
            y = conv2d(3 * self.hidden_dims[i], 3, dtype=self.dtype, name=str(i))(x)
            out.append(tuple(jnp.split(y, 3, axis=-1)))
        return out


class SharedBackboneHead(nn.Module):
    """`conv2`: ResidualBlock(128, 128, instance) + conv3x3 128 -> 256 on the context trunk (realtime model)."""

    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x):
        x = ResidualBlock(128, 128, "instance", 1, dtype=self.dtype, name="0")(x)
        return conv2d(256, 3, dtype=self.dtype, name="1")(x)


def normalize_image(image: jax.Array) -> jax.Array:
    """0..255 -> -1..1, the reference's `2 * (img / 255) - 1`."""
    return 2.0 * (image.astype(jnp.float32) / 255.0) - 1.0


class RAFTStereo(nn.Module):
    """The network's parameters and its per-stage computations; images are NHWC in 0..255.

    Call the module (`init`) to create every parameter the configuration uses.
    """

    config: RAFTStereoConfig
    dtype: Any = jnp.float32
    train: bool = False

    def setup(self):
        cfg = self.config
        dims = cfg.hidden_dims
        self.cnet = MultiBasicEncoder(output_dim=(dims, dims), norm_fn=cfg.context_norm,
                                      downsample=cfg.n_downsample, train=self.train, dtype=self.dtype)
        self.update_block = BasicMultiUpdateBlock(dims, cfg.n_gru_layers, cfg.n_downsample, self.dtype)
        self.context_zqr_convs = ContextZqrConvs(dims, cfg.n_gru_layers, self.dtype)
        if cfg.shared_backbone:
            self.conv2 = SharedBackboneHead(self.dtype)
        else:
            self.fnet = BasicEncoder(output_dim=256, norm_fn="instance", downsample=cfg.n_downsample,
                                     train=self.train, dtype=self.dtype)

    def encode(self, image1: jax.Array, image2: jax.Array):
        """Features and the initial GRU state from (N, H, W, 3) images in 0..255.

        Returns `(fmap1, fmap2, net, inp)`: (N, h, w, 256) features at 1/2**n_downsample, the hidden states
        per level (tanh of the context heads), and per level the (cz, cr, cq) context biases.
        """
        cfg = self.config
        x1 = normalize_image(image1).astype(self.dtype)
        x2 = normalize_image(image2).astype(self.dtype)
        if cfg.shared_backbone:
            levels, trunk = self.cnet(jnp.concatenate([x1, x2], 0), num_layers=cfg.n_gru_layers, dual_inp=True)
            fmap1, fmap2 = jnp.split(self.conv2(trunk), 2, axis=0)
        else:
            levels = self.cnet(x1, num_layers=cfg.n_gru_layers)
            fmap1, fmap2 = jnp.split(self.fnet(jnp.concatenate([x1, x2], 0)), 2, axis=0)
        net = [jnp.tanh(level[0]) for level in levels]
        inp = self.context_zqr_convs([nn.relu(level[1]) for level in levels])
        return fmap1, fmap2, net, inp

    def refine(self, net, inp, corr, flow):
        """One iteration's GRU updates (with the slow-fast pre-updates when configured); new `net`."""
        n, slow_fast = self.config.n_gru_layers, self.config.slow_fast_gru
        if n == 3 and slow_fast:
            net = self.update_block(net, inp, iter32=True, iter16=False, iter08=False)
        if n >= 2 and slow_fast:
            net = self.update_block(net, inp, iter32=n == 3, iter16=True, iter08=False)
        return self.update_block(net, inp, corr, flow, iter32=n == 3, iter16=n >= 2)

    def delta_flow(self, net0):
        return self.update_block.delta_flow(net0)

    def upsample_mask(self, net0):
        return self.update_block.upsample_mask(net0)

    def __call__(self, image1, image2):
        """Initialisation pass: one iteration at zero flow; returns the upsampled flow (N, H, W)."""
        fmap1, fmap2, net, inp = self.encode(image1, image2)
        pyramid = build_corr_pyramid(fmap1, fmap2, self.config.corr_levels)
        n, h, w = fmap1.shape[:3]
        x0 = jnp.broadcast_to(jnp.arange(w, dtype=jnp.float32), (n, h, w))
        corr = lookup_corr(pyramid, x0, self.config.corr_radius).astype(self.dtype)
        net = self.refine(net, inp, corr, jnp.zeros((n, h, w, 2), self.dtype))
        flow = self.delta_flow(net[0])
        return convex_upsample(flow, self.upsample_mask(net[0]), self.config.downsample_factor)


def raft_stereo_forward(model: RAFTStereo, variables, image1: jax.Array, image2: jax.Array, iters: int, *,
                        all_predictions: bool = False):
    """The reference's forward pass as one program: encoders, correlation, `iters` scanned updates.

    Args:
      model: the module (its config and compute dtype).
      variables: `{'params': ..., 'batch_stats': ...}`.
      image1, image2: (N, H, W, 3) in 0..255, H and W multiples of 2**n_downsample (already padded).
      iters: refinement iterations.
      all_predictions: also upsample every iteration (training, `predictions`); otherwise only the last.
    Returns:
      `(flow_lowres, flow_up)`: (N, h, w) x-flow at feature resolution after the last iteration, and the
      upsampled x-flow, (iters, N, H, W) with `all_predictions`, else (N, H, W).  Disparity is -flow.
    """
    cfg = model.config
    apply = lambda method, *args: model.apply(variables, *args, method=method)
    fmap1, fmap2, net, inp = apply(RAFTStereo.encode, image1, image2)
    pyramid = build_corr_pyramid(fmap1, fmap2, cfg.corr_levels)
    n, h, w = fmap1.shape[:3]
    x0 = jnp.broadcast_to(jnp.arange(w, dtype=jnp.float32), (n, h, w))

    def upsample(x1, net0):
        return convex_upsample(x1 - x0, apply(RAFTStereo.upsample_mask, net0), cfg.downsample_factor)

    def step(carry, _):
        net, x1 = carry
        x1 = jax.lax.stop_gradient(x1)  # the reference detaches coords1 at the start of every iteration
        corr = lookup_corr(pyramid, x1, cfg.corr_radius).astype(model.dtype)
        flow_x = (x1 - x0).astype(model.dtype)
        flow = jnp.stack([flow_x, jnp.zeros_like(flow_x)], axis=-1)
        net = apply(RAFTStereo.refine, net, inp, corr, flow)
        x1 = x1 + apply(RAFTStereo.delta_flow, net[0])
        return (net, x1), (upsample(x1, net[0]) if all_predictions else None)

    (net, x1), ups = jax.lax.scan(step, (net, x0), None, length=iters)
    flow_up = ups if all_predictions else upsample(x1, net[0])
    return x1 - x0, flow_up
