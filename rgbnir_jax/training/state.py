"""The train state, the one-cycle schedule, the optimiser, and freezing by parameter path.

Parameter paths are the PyTorch names joined by '/', e.g. `fnet/layer1.0/conv1/kernel` (see
`rgbnir_jax.checkpoint`); `frozen` and `trainable` options are regular expressions searched in them.
"""

from __future__ import annotations

import re
from typing import Any, Sequence

import flax
import flax.struct
import jax
import jax.numpy as jnp
import optax

__all__ = ["TrainState", "one_cycle_schedule", "trainable_labels", "make_optimizer", "create_state",
           "param_paths"]

TRAINABLE, FROZEN = "trainable", "frozen"


@flax.struct.dataclass
class TrainState:
    """Everything a resumed run needs besides the data iterator.

    step: int32 scalar, updates applied; params: the float32 parameters; model_state: the non-trainable
    collections (`batch_stats`, frozen: running statistics are never updated); opt_state: optax state;
    rng: uint32 (2,) base key (step k uses `fold_in(rng, k)`); bad_step: int32 scalar, the first step whose
    loss or gradient was not finite, -1 while every step was finite (once set, no update is applied).
    """

    step: jax.Array
    params: Any
    model_state: Any
    opt_state: Any
    rng: jax.Array
    bad_step: jax.Array


def param_paths(params: Any) -> list[str]:
    """Every parameter's '/'-joined path, in flattening order."""
    return ["/".join(k) for k in flax.traverse_util.flatten_dict(flax.core.unfreeze(params))]


def trainable_labels(params: Any, *, frozen: Sequence[str] = (), trainable: Sequence[str] = ()) -> Any:
    """A tree like `params` of 'trainable' / 'frozen' labels.

    A parameter is frozen when its path matches (`re.search`) any `frozen` pattern, or when `trainable` is
    given and it matches none of those.  Raises ValueError for a pattern that is invalid or matches nothing
    (a typo would otherwise silently train or freeze the wrong part) and when nothing is left to train.
    """
    flat = flax.traverse_util.flatten_dict(flax.core.unfreeze(params))
    paths = {k: "/".join(k) for k in flat}
    for kind, patterns in (("frozen", frozen), ("trainable", trainable)):
        for pattern in patterns:
            try:
                regex = re.compile(pattern)
            except re.error as e:
                raise ValueError(f"bad {kind} pattern {pattern!r}: {e}") from None
            if not any(regex.search(p) for p in paths.values()):
                raise ValueError(f"{kind} pattern {pattern!r} matches no parameter; paths look like "
                                 f"{sorted(paths.values())[:3]}")

    def label(path: str) -> str:
        if any(re.search(p, path) for p in frozen):
            return FROZEN
        if trainable and not any(re.search(p, path) for p in trainable):
            return FROZEN
        return TRAINABLE

    labels = {k: label(p) for k, p in paths.items()}
    if TRAINABLE not in labels.values():
        raise ValueError("every parameter is frozen: nothing to train (check `frozen` / `trainable`)")
    return flax.traverse_util.unflatten_dict(labels)


def one_cycle_schedule(*, peak_value: float, total_steps: int, warmup_fraction: float = 0.01,
                       div_factor: float = 25.0, final_div_factor: float = 1e4) -> optax.Schedule:
    """PyTorch's `OneCycleLR(anneal_strategy='linear')`: linear from peak/div_factor up to `peak_value` over
    the first `warmup_fraction` of `total_steps`, then linear down to peak/(div_factor*final_div_factor)."""
    if total_steps < 2:
        raise ValueError(f"total_steps must be at least 2, got {total_steps}")
    warmup = max(1, int(warmup_fraction * total_steps))
    start, end = peak_value / div_factor, peak_value / (div_factor * final_div_factor)
    return optax.join_schedules([optax.linear_schedule(start, peak_value, warmup),
                                 optax.linear_schedule(peak_value, end, max(1, total_steps - warmup))], [warmup])


def make_optimizer(labels: Any, *, learning_rate: float, total_steps: int, weight_decay: float = 1e-5,
                   warmup_fraction: float = 0.01, clip_norm: float = 1.0, eps: float = 1e-8
                   ) -> tuple[optax.GradientTransformation, optax.Schedule]:
    """AdamW with the one-cycle schedule and global-norm clipping on the trainable parameters only.

    Frozen parameters get zero updates (`optax.set_to_zero`, no optimiser state), so they never change and
    their weight gradients are dead code that XLA removes.  Returns `(optimizer, schedule)`.
    """
    schedule = one_cycle_schedule(peak_value=learning_rate, total_steps=total_steps,
                                  warmup_fraction=warmup_fraction)
    train = optax.chain(optax.clip_by_global_norm(clip_norm) if clip_norm > 0 else optax.identity(),
                        optax.adamw(schedule, eps=eps, weight_decay=weight_decay))
    return optax.multi_transform({TRAINABLE: train, FROZEN: optax.set_to_zero()}, labels), schedule


def create_state(variables: Any, optimizer: optax.GradientTransformation, seed: int) -> TrainState:
    """A fresh state at step 0 from `{'params': ..., other collections}`."""
    variables = flax.core.unfreeze(variables)
    params = variables.pop("params")
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), params)
    return TrainState(step=jnp.zeros((), jnp.int32), params=params, model_state=variables,
                      opt_state=optimizer.init(params), rng=jax.random.PRNGKey(seed),
                      bad_step=jnp.full((), -1, jnp.int32))
