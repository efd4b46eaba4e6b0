"""The one refinement loop of both stereo models: GRU updates over a schedule of correlation volumes.

RAFT-Stereo is a schedule of one volume (the images' features); the paper's feature-fusion model a schedule of
several (by default the fused volume, then the NIR one: Kim and Baek 2025, Sec. 4.2).  Every update looks up
the correlation of its volume at the current match, runs the GRUs (with RAFT-Stereo's slow-fast pre-updates
when configured), and moves the match by the flow head's output; the match coordinates are detached before
every update, as both references do.  `stereo_forward` runs the encoder once and then `iters` iterations of
the whole schedule in one `jax.lax.scan`, so an inference is one jitted program.

Warm start: RAFT-Stereo's `forward(..., flow_init)` sets `coords1 = coords0 + flow_init` (feature resolution
and pixels) before the first update, as RAFT's Sintel warm start feeds back the previous frame's
`coords1 - coords0`; `flow_init_from_disparity` makes it from a full-resolution disparity.

A model plugs in through `encode(*images) -> Encoding` and three submodules under the reference's names:
`update_block` (a `BasicMultiUpdateBlock`), and its `config` (a `RAFTStereoConfig`) and `kernels` (whose
`dtype` the correlation features and the flow are cast to).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from rgbnir_jax.models.corr import build_corr_pyramid, lookup_corr
from rgbnir_jax.models.upsample import convex_upsample


class Encoding(NamedTuple):
    """What the encoders give the refinement loop.

    fmaps: {volume: (left, right)} (N, h, w, C) matching features per volume of the schedule.
    net: the GRU hidden states per level, finest first.  inp: per level the (cz, cr, cq) context biases.
    """

    fmaps: dict
    net: list
    inp: list


def context_state(levels, context_zqr_convs) -> tuple[list, list]:
    """(net, inp) from the context heads: tanh of the hidden heads (float32, as the GRUs keep them: see
    `rgbnir_jax.models.update.ConvGRU`), `context_zqr_convs` of relu(context)."""
    net = [jnp.tanh(level[0].astype(jnp.float32)) for level in levels]
    return net, context_zqr_convs([nn.relu(level[1]) for level in levels])


def gru_update(module, net, inp, corr, flow):
    """One iteration's GRU updates of `module.update_block` (after the slow-fast pre-updates); new `net`."""
    n, slow_fast = module.config.n_gru_layers, module.config.slow_fast_gru
    block = module.update_block
    if n == 3 and slow_fast:
        net = block(net, inp, iter32=True, iter16=False, iter08=False)
    if n >= 2 and slow_fast:
        net = block(net, inp, iter32=n == 3, iter16=True, iter08=False)
    return block(net, inp, corr, flow, iter32=n == 3, iter16=n >= 2)


def _delta_flow(module, net0):
    return module.update_block.delta_flow(net0)


def _upsample_mask(module, net0):
    return module.update_block.upsample_mask(net0)


def _schedule_pass(call: Callable, enc: Encoding, pyramids: dict, schedule: tuple, config, dtype,
                   all_predictions: bool):
    """`carry -> (carry, upsampled flows)` running one GRU update per volume of `schedule`.

    `call(fn, *args)` runs `fn(module, *args)` on the model: bound inside the module (initialisation) or
    through `model.apply(variables, ...)` (the forward pass).  carry = (net, x1), x1 the (N, h, w) match.
    """
    n, h, w = next(iter(enc.fmaps.values()))[0].shape[:3]
    x0 = jnp.broadcast_to(jnp.arange(w, dtype=jnp.float32), (n, h, w))

    def upsample(x1, net0):
        return convex_upsample(x1 - x0, call(_upsample_mask, net0), config.downsample_factor)

    def run(carry):
        net, x1 = carry
        outs = []
        for volume in schedule:
            x1 = jax.lax.stop_gradient(x1)
            corr = lookup_corr(pyramids[volume], x1, config.corr_radius).astype(dtype)
            flow_x = (x1 - x0).astype(dtype)
            flow = jnp.stack([flow_x, jnp.zeros_like(flow_x)], axis=-1)
            net = call(gru_update, net, enc.inp, corr, flow)
            x1 = x1 + call(_delta_flow, net[0])
            if all_predictions:
                outs.append(upsample(x1, net[0]))
        return (net, x1), outs

    return run, x0, upsample


def flow_init_from_disparity(disparity: jax.Array, factor: int) -> jax.Array:
    """A full-resolution disparity as the loop's initial x-flow at feature resolution (the reference's `flow_init`).

    Args:
      disparity: (N, H, W) positive disparity in full-resolution pixels, H and W multiples of `factor`.
      factor: 2**n_downsample, input pixels per feature pixel.
    Returns:
      (N, H / factor, W / factor) float32 x-flow in feature pixels: minus the mean of each factor x factor
      block, divided by `factor` (the inverse of the convex upsampling's `factor * flow` for a flow that is
      constant over a block).
    """
    n, h, w = disparity.shape
    if h % factor or w % factor:
        raise ValueError(f"disparity must have H and W divisible by {factor}, got shape {disparity.shape}")
    blocks = disparity.astype(jnp.float32).reshape(n, h // factor, factor, w // factor, factor)
    return -blocks.mean(axis=(2, 4)) / factor


def init_pass(module, enc: Encoding) -> jax.Array:
    """The modules' `__call__` (what `init` traces): one iteration of the schedule; the last upsampled flow."""
    cfg = module.config
    pyramids = {v: build_corr_pyramid(l, r, cfg.corr_levels) for v, (l, r) in enc.fmaps.items()}
    run, x0, _ = _schedule_pass(lambda fn, *a: fn(module, *a), enc, pyramids, module.schedule, cfg,
                                module.kernels.dtype, True)
    _, outs = run((enc.net, x0))
    return outs[-1]


def stereo_forward(model: Any, variables, images: tuple, iters: int, *, all_predictions: bool = False,
                   flow_init: jax.Array | None = None):
    """The reference's forward pass as one program: encoders, correlation pyramids, `iters` scanned iterations.

    Args:
      model: `RAFTStereo` or `RAFTStereoFusion` (its config, schedule and `kernels.dtype`).
      variables: `{'params': ..., 'batch_stats': ...}`.
      images: the model's `encode` arguments, (N, H, W, C) in 0..255, H and W multiples of 2**n_downsample.
      iters: iterations; each runs one GRU update per volume of `model.schedule`.
      all_predictions: upsample every update (training, `predictions`); otherwise only the last.
      flow_init: optional (N, h, w) initial x-flow at feature resolution, in feature pixels (negative for a
        positive disparity; `flow_init_from_disparity`); the first update starts from `x0 + flow_init`.
        None starts from zero flow.  The GRU states start from the context encoder either way.
    Returns:
      `(flow_lowres, flow_up)`: (N, h, w) x-flow at feature resolution after the last update, and the
      upsampled x-flow, (iters * len(schedule), N, H, W) with `all_predictions`, else (N, H, W).
      Disparity is -flow.
    """
    cfg = model.config
    call = lambda fn, *args: model.apply(variables, *args, method=fn)
    enc = model.apply(variables, *images, method=type(model).encode)
    pyramids = {v: build_corr_pyramid(l, r, cfg.corr_levels) for v, (l, r) in enc.fmaps.items()}
    run, x0, upsample = _schedule_pass(call, enc, pyramids, model.schedule, cfg, model.kernels.dtype, all_predictions)

    def step(carry, _):
        carry, outs = run(carry)
        return carry, (jnp.stack(outs) if all_predictions else None)

    if flow_init is not None and tuple(flow_init.shape) != x0.shape:
        raise ValueError(f"flow_init must have the features' shape (N, h, w) = {x0.shape}, got {flow_init.shape}")
    x_start = x0 if flow_init is None else x0 + flow_init.astype(jnp.float32)
    (net, x1), ups = jax.lax.scan(step, (enc.net, x_start), None, length=iters)
    if all_predictions:
        flow_up = ups.reshape((-1,) + ups.shape[2:])
    else:
        flow_up = upsample(x1, net[0])
    return x1 - x0, flow_up
