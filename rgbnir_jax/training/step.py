"""The pure train step: gradients (optionally accumulated over micro-batches), clipping, AdamW, metrics, and
the non-finite guard; `make_train_step` jits it with the state donated and the batch split over devices."""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax

from rgbnir_jax.training.memory import train_step_compiler_options
from rgbnir_jax.training.state import TRAINABLE, TrainState

__all__ = ["train_step", "make_train_step", "frozen_constant"]


def frozen_constant(loss_fn: Callable, labels: Any) -> Callable:
    """`loss_fn` with the frozen parameters behind `stop_gradient`: JAX then differentiates only through what
    the trainable ones reach (their gradients are zeros), so no frozen layer's weight gradient, and no
    activation kept only for one, is ever traced (the refinement loop with a frozen update block stores none
    of its convolution inputs; see `rgbnir_jax.ops.cpu_conv`)."""

    def wrapped(params, *args):
        params = jax.tree_util.tree_map(lambda p, l: p if l == TRAINABLE else jax.lax.stop_gradient(p),
                                        params, labels)
        return loss_fn(params, *args)

    return wrapped


def _grads(loss_fn, params, model_state, batch, key, accum_steps: int):
    """Mean loss, metrics and gradients over `accum_steps` equal micro-batches (a `lax.scan`, no unrolling).

    Micro-batch k takes rows k, k + accum, k + 2 accum, ... so that every micro-batch keeps the batch's
    device sharding (contiguous blocks of rows per device).
    """
    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
    if accum_steps == 1:
        (loss, metrics), grads = grad_fn(params, model_state, batch, key)
        return loss, metrics, grads

    def split(x):
        return jnp.swapaxes(x.reshape((x.shape[0] // accum_steps, accum_steps) + x.shape[1:]), 0, 1)

    micro = jax.tree_util.tree_map(split, batch)

    def body(carry, inputs):
        k, mb = inputs
        return jax.tree_util.tree_map(jnp.add, carry, grad_fn(params, model_state, mb, k)), None

    first = jax.tree_util.tree_map(lambda x: x[0], micro)
    shapes = jax.eval_shape(grad_fn, params, model_state, first, key)  # ((loss, metrics), grads)
    zeros = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
    ((loss, metrics), grads), _ = jax.lax.scan(body, zeros, (jax.random.split(key, accum_steps), micro))
    loss, metrics, grads = jax.tree_util.tree_map(lambda x: x / accum_steps, (loss, metrics, grads))
    return loss, metrics, grads


def train_step(state: TrainState, batch: dict, *, loss_fn: Callable, optimizer: optax.GradientTransformation,
               schedule: optax.Schedule, labels: Any, accum_steps: int = 1) -> tuple[TrainState, dict]:
    """One optimiser update.

    Returns `(new_state, metrics)`; metrics are float32 scalars: `loss` and the task's parts, `epe`, `px1`,
    `px3`, `px5`, `grad_norm` (global norm of the trainable gradients before clipping), `lr` (the rate this
    update used), `finite` (1 if loss and gradient norm were finite).  When they are not, or an earlier step
    was not (`state.bad_step >= 0`), the state is returned unchanged except `bad_step`, which records the
    first bad step; the loop stops on it and never checkpoints such a state.
    """
    key = jax.random.fold_in(state.rng, state.step)
    loss, metrics, grads = _grads(frozen_constant(loss_fn, labels), state.params, state.model_state, batch, key,
                                  accum_steps)
    trainable = jax.tree_util.tree_map(lambda g, l: g if l == TRAINABLE else None, grads, labels)
    grad_norm = optax.tree.norm(trainable)
    updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    finite = jnp.isfinite(loss) & jnp.isfinite(grad_norm)
    apply = finite & (state.bad_step < 0)
    keep = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(apply, a, b), new, old)
    new_state = state.replace(
        step=jnp.where(apply, state.step + 1, state.step),
        params=keep(params, state.params),
        opt_state=keep(opt_state, state.opt_state),
        bad_step=jnp.where((state.bad_step < 0) & ~finite, state.step, state.bad_step),
    )
    metrics = {**{k: jnp.asarray(v, jnp.float32) for k, v in metrics.items()}, "loss": loss.astype(jnp.float32),
               "grad_norm": grad_norm, "lr": jnp.asarray(schedule(state.step), jnp.float32),
               "finite": finite.astype(jnp.float32)}
    return new_state, metrics


def make_train_step(*, loss_fn: Callable, optimizer: optax.GradientTransformation, schedule: optax.Schedule,
                    labels: Any, state_sharding: Any, batch_sharding: Any, accum_steps: int = 1) -> Callable:
    """`jit(train_step)` with the state donated, the state replicated and the batch split along its first
    axis (`state_sharding`, `batch_sharding` from `rgbnir_jax.training.sharding`).  Compiles once per batch
    shape, on the CPU with `memory.TRAIN_STEP_CPU_OPTIONS` (a resumed run loads it from the command lines'
    compilation cache, `rgbnir_jax.cli.compile_cache`)."""

    def step(state, batch):
        return train_step(state, batch, loss_fn=loss_fn, optimizer=optimizer, schedule=schedule, labels=labels,
                          accum_steps=accum_steps)

    replicated = jax.sharding.NamedSharding(batch_sharding.mesh, jax.sharding.PartitionSpec())
    return jax.jit(step, in_shardings=(state_sharding, batch_sharding), out_shardings=(state_sharding, replicated),
                   donate_argnums=0, compiler_options=train_step_compiler_options())
