"""PyTorch state dicts <-> flax variables by name: the variable `('params', 'fnet', 'layer1.0', 'conv1', 'kernel')`
is the tensor `fnet.layer1.0.conv1.weight` (leaf names by `LEAF_TO_TORCH`; conv kernels OIHW <-> HWIO).  Every
tensor of a checkpoint must be used, be the reference's alias of a used one (`downsample.1` for `norm3`), be a
`num_batches_tracked` counter, or sit under a prefix the configuration does not use.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any, Iterable, Mapping

import jax
import numpy as np

from rgbnir_jax.checkpoint.detect import describe_checkpoint, strip_module_prefix

LEAF_TO_TORCH = {"kernel": "weight", "scale": "weight", "bias": "bias", "mean": "running_mean",
                 "var": "running_var"}
SHOWN_KEYS = 4  # keys named per kind of mismatch in the error message


class CheckpointMismatchError(ValueError):
    """The checkpoint does not fit the model: missing, unexpected or mis-shaped tensors (listed)."""


@dataclasses.dataclass
class LoadReport:
    """What happened to each tensor of a checkpoint."""

    loaded: list[str]
    aliases: list[str]
    ignored: list[str]
    counters: list[str]


def torch_key(path: tuple[str, ...]) -> str:
    """('params', 'fnet', 'conv1', 'kernel') -> 'fnet.conv1.weight'."""
    *modules, leaf = path[1:]
    return ".".join([*modules, LEAF_TO_TORCH.get(leaf, leaf)])


def reference_alias(key: str) -> str | None:
    """The key that `key` duplicates in the reference's modules, if any (`downsample.1` is `norm3`)."""
    alias = re.sub(r"\.downsample\.1\.", ".norm3.", key)
    return alias if alias != key else None


def to_flax_array(value: np.ndarray, leaf: str, shape: tuple[int, ...]) -> np.ndarray:
    """A reference tensor as the flax leaf `leaf` of `shape`: float32, OIHW kernels as HWIO; ValueError on a
    shape mismatch."""
    value = np.asarray(value)
    if value.dtype == np.float16 or value.dtype == np.float64:
        value = value.astype(np.float32)
    if leaf == "kernel" and value.ndim == 4:
        value = value.transpose(2, 3, 1, 0)
    if tuple(value.shape) != tuple(shape):
        raise ValueError(f"shape {value.shape} (as flax) where the model expects {tuple(shape)}")
    return value


def path_names(path) -> tuple[str, ...]:
    """A `tree_flatten_with_path` key path as plain strings: ('params', 'fnet', 'conv1', 'kernel')."""
    return tuple(str(getattr(k, "key", k)) for k in path)


def state_dict_to_variables(state_dict: Mapping[str, Any], template: Any, *,
                            ignore_prefixes: Iterable[str] = (), what: str = "checkpoint") -> tuple[Any, LoadReport]:
    """`(variables, report)`: a tree shaped like `template` (the model's variables or their `jax.eval_shape`)
    with numpy float32 leaves from `state_dict` (reference names; a `module.` prefix removed), the keys under
    `ignore_prefixes` (modules this configuration never runs) accounted, not loaded.  Raises
    `CheckpointMismatchError` naming `what` and listing missing, unexpected and mis-shaped tensors."""
    state = strip_module_prefix(state_dict)
    ignore_prefixes = tuple(ignore_prefixes)
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    values, missing, bad_shape, used = [], [], [], set()
    for path, spec in leaves:
        names = path_names(path)
        key = torch_key(names)
        if key not in state:
            missing.append(key)
            values.append(None)
            continue
        used.add(key)
        try:
            values.append(to_flax_array(state[key], names[-1], spec.shape))
        except ValueError as err:
            bad_shape.append(f"{key}: {err}")
            values.append(None)
    report = LoadReport(loaded=sorted(used), aliases=[], ignored=[], counters=[])
    unexpected = []
    for key in state:
        if key in used:
            continue
        if key.endswith("num_batches_tracked"):
            report.counters.append(key)
        elif key.startswith(ignore_prefixes):
            report.ignored.append(key)
        elif (target := reference_alias(key)) is not None and target in used:
            if not np.array_equal(np.asarray(state[key]), np.asarray(state[target])):
                bad_shape.append(f"{key}: differs from {target}, which it should duplicate")
            report.aliases.append(key)
        else:
            unexpected.append(key)
    if missing or unexpected or bad_shape:
        parts = [f"the {what} does not fit this model; it looks like {describe_checkpoint(state)}"]
        for title, keys in (("missing", missing), ("unexpected", sorted(unexpected)),
                            ("mismatched", bad_shape)):
            if keys:
                more = f", ... ({len(keys) - SHOWN_KEYS} more)" if len(keys) > SHOWN_KEYS else ""
                parts.append(f"{len(keys)} {title} ({', '.join(keys[:SHOWN_KEYS])}{more})")
        raise CheckpointMismatchError("; ".join(parts))
    return jax.tree_util.tree_unflatten(treedef, values), report


def variables_to_state_dict(variables: Any) -> dict[str, np.ndarray]:
    """The inverse mapping (flax -> reference names, OIHW kernels), e.g. to export to PyTorch."""
    out = {}
    for path, value in jax.tree_util.tree_flatten_with_path(variables)[0]:
        names = path_names(path)
        value = np.asarray(value)
        if names[-1] == "kernel" and value.ndim == 4:
            value = value.transpose(3, 2, 0, 1)
        out[torch_key(names)] = value
    return out
