"""Initialisers declared on the layers, and fresh variables drawn on the host without compiling the model.

Every layer names the PyTorch initialisation its reference layer gets (`declared(kind, fan_in=...)`):

- "torch": PyTorch's default for `nn.Conv2d` weights and biases, uniform in +-1/sqrt(fan_in)
  (`kaiming_uniform_(a=sqrt(5))` reduces to that);
- "kaiming_fan_out": `nn.init.kaiming_normal_(mode='fan_out', nonlinearity='relu')`, normal with std
  sqrt(2 / fan_out), which the reference's encoders apply to each of their convolutions (core/extractor.py);
- "xavier_normal_0.1": `nn.init.xavier_normal_` then `weight *= 0.1`, normal with std
  0.1 * sqrt(2 / (fan_in + fan_out)), which the release gives its global attention's convolutions
  (net/fusion.py `GlobalAttentionModule`);
- "ones", "zeros": norm scales and biases.

Fans count the kernel's receptive field as PyTorch does: fan_in = in * k * k, fan_out = out * k * k.

The declared kind travels with the parameter as flax metadata (`Declared`, unboxed when the model runs), so
`fresh_variables` can read it from `jax.eval_shape(module.init, ...)` and draw every leaf with numpy: a fresh
model costs a trace, not a compilation of its forward pass.  Leaves without a declaration (the running
statistics of batch norms) start at mean 0 and variance 1, as in both frameworks.
"""

from __future__ import annotations

from typing import Any, Callable

import flax.linen as nn
import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

KINDS = ("torch", "kaiming_fan_out", "xavier_normal_0.1", "ones", "zeros")
NORMAL_KINDS = ("kaiming_fan_out", "xavier_normal_0.1")


class Declared(flax.struct.PyTreeNode, nn.meta.AxisMetadata):
    """A parameter value with the initialiser it was declared with (`kind`, `fan_in`, `fan_out`)."""

    value: Any
    kind: str = flax.struct.field(pytree_node=False)
    fan_in: int = flax.struct.field(pytree_node=False, default=1)
    fan_out: int = flax.struct.field(pytree_node=False, default=1)

    def unbox(self):
        return self.value

    def replace_boxed(self, val):
        return self.replace(value=val)

    def add_axis(self, index, params):
        return self

    def remove_axis(self, index, params):
        return self


def std_or_bound(kind: str, fan_in: int, fan_out: int) -> float:
    """The normal kinds' standard deviation, or the uniform bound of "torch"."""
    if kind == "kaiming_fan_out":
        return (2.0 / fan_out) ** 0.5
    if kind == "xavier_normal_0.1":
        return 0.1 * (2.0 / (fan_in + fan_out)) ** 0.5
    return 1.0 / fan_in ** 0.5


def declared(kind: str, *, fan_in: int = 1, fan_out: int = 1) -> Callable:
    """A flax initialiser for `kind` (see the module doc) that records the kind on the parameter."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")

    def init(key, shape, dtype=jnp.float32):
        s = std_or_bound(kind, fan_in, fan_out)
        if kind == "torch":
            value = jax.random.uniform(key, shape, dtype, -s, s)
        elif kind in NORMAL_KINDS:
            value = s * jax.random.normal(key, shape, dtype)
        else:
            value = (jnp.ones if kind == "ones" else jnp.zeros)(shape, dtype)
        return Declared(value, kind, fan_in, fan_out)

    return init


def _draw(leaf, path, rng: np.random.Generator):
    if isinstance(leaf, Declared):
        spec, kind = leaf.value, leaf.kind
        s = std_or_bound(kind, leaf.fan_in, leaf.fan_out)
        if kind == "torch":
            value = rng.uniform(-s, s, spec.shape)
        elif kind in NORMAL_KINDS:
            value = s * rng.standard_normal(spec.shape)
        else:
            value = np.full(spec.shape, 1.0 if kind == "ones" else 0.0)
        return jax.device_put(np.asarray(value, spec.dtype))  # a copy, no program compiled per shape
    running_var = str(getattr(path[-1], "key", path[-1])) == "var"
    return jax.device_put(np.full(leaf.shape, 1.0 if running_var else 0.0, leaf.dtype))


def fresh_variables(shapes: Any, seed: int = 0) -> Any:
    """Variables drawn on the host for a `jax.eval_shape(module.init, ...)` tree (with `Declared` boxes)."""
    rng = np.random.default_rng(seed)
    return jax.tree_util.tree_map_with_path(lambda path, leaf: _draw(leaf, path, rng), shapes,
                                            is_leaf=lambda x: isinstance(x, Declared))


def declared_shapes(module: nn.Module, *inputs) -> Any:
    """The variables' structure of `module` for example `inputs`, declarations included (nothing computed)."""
    return jax.eval_shape(module.init, jax.random.PRNGKey(0), *inputs)


def unboxed_shapes(shapes: Any) -> Any:
    """`shapes` with the declarations removed: the plain structure checkpoints are read into."""
    return nn.meta.unbox(shapes)
