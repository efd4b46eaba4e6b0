"""Deployment: a stereo model's disparity program as a serialized `jax.export` artifact (`export_stablehlo`,
`load_exported`: jax only) or an ONNX graph (`to_onnx`, `load_onnx`: the `[export]` extra).

Both fix the input shape, the iteration count and the weights (constants), so the file alone computes the
disparity.  Inputs are float32 (N, H, W, 3) images in 0..255 named like the model's arguments (`left`, `right`;
for the feature-fusion model `rgb_left`, `rgb_right` and (N, H, W, 1) `nir_left`, `nir_right`), plus an
(N, H, W) `init` disparity with `warm_start=True`; the output `disparity` is (N, H, W) float32 pixels.  The
padding to multiples of 32 and the crop back are in the graph, so any H and W export.

`to_onnx` converts the traced jaxpr's primitives, not flax modules: jax2onnx's flax plugin replaces
`flax.linen.avg_pool` with one taking only string padding, which the GRU pyramid's explicit
`((1, 1), (1, 1))` does not fit.
"""

from __future__ import annotations

import os
import pathlib
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from rgbnir_jax.contract import check_positive_int
from rgbnir_jax.files.atomic import write_atomically
from rgbnir_jax.inference.models import FeatureFusionModel, StereoModel

OUTPUT_NAME = "disparity"
INIT_NAME = "init"
# input names by input count: the two stereo models, each without and with a warm start
_NAMES = {len(m.images) + warm: tuple(n for n, _ in m.images) + ((INIT_NAME,) if warm else ())
          for m in (StereoModel, FeatureFusionModel) for warm in (0, 1)}


def input_specs(model, *, height: int, width: int, batch: int = 1, warm_start: bool = False) -> dict:
    """`{name: jax.ShapeDtypeStruct}` of the exported program's inputs, in call order (all float32)."""
    if not isinstance(model, (StereoModel, FeatureFusionModel)):
        raise ValueError(f"model must be a StereoModel or FeatureFusionModel, got {type(model).__name__}")
    n, h, w = (check_positive_int(v, name) for v, name in ((batch, "batch"), (height, "height"), (width, "width")))
    specs = {name: jax.ShapeDtypeStruct((n, h, w, c), jnp.float32) for name, c in model.images}
    if warm_start:
        specs[INIT_NAME] = jax.ShapeDtypeStruct((n, h, w), jnp.float32)
    return specs


def _positional(model, iters: int, warm_start: bool) -> Callable:
    fn = model.disparity_fn(iters, kernels="xla")  # plain lax: the artifact may run on another backend
    if warm_start:
        return lambda *arrays: fn(*arrays[:-1], init=arrays[-1])
    return lambda *arrays: fn(*arrays)


def export_stablehlo(model, path, *, height: int, width: int, iters: int, batch: int = 1,
                     warm_start: bool = False, platforms: tuple[str, ...] | None = None):
    """Write the disparity program of a `StereoModel` or `FeatureFusionModel` to `path` as the bytes of
    `jax.export.Exported.serialize()` (StableHLO) and return the `Exported`.  `height`, `width` (pixels),
    `iters` and `batch` are fixed in it; `warm_start` adds the (N, H, W) `init` input; `platforms`: lowering
    platforms, e.g. ("cpu", "cuda"), default the current backend."""
    specs = input_specs(model, height=height, width=width, batch=batch, warm_start=warm_start)
    fn = _positional(model, check_positive_int(iters, "iters"), warm_start)
    exported = jax.export.export(jax.jit(fn), platforms=platforms)(*specs.values())
    write_atomically(path, bytes(exported.serialize()))
    return exported


def _caller(names: tuple[str, ...], shapes: list[tuple], run: Callable) -> Callable:
    def fn(*arrays):
        if len(arrays) != len(names):
            raise ValueError(f"expected {len(names)} inputs ({', '.join(names)}), got {len(arrays)}")
        values = []
        for name, shape, value in zip(names, shapes, arrays):
            value = np.asarray(value, np.float32)
            if shape[0] == 1 and value.ndim == len(shape) - 1:  # an unbatched image or init: a batch of one
                value = value[None]
            if value.shape != tuple(shape):
                raise ValueError(f"{name} must have the exported shape {tuple(shape)}, got {value.shape}")
            values.append(value)
        return run(*values)

    fn.input_names = names
    return fn


def load_exported(path) -> Callable:
    """A callable `fn(*images[, init]) -> (N, H, W)` disparity from an `export_stablehlo` file (jax only).

    Inputs are converted to float32 and must have the exported shapes (ValueError naming the input); with
    batch 1 an unbatched (H, W, C) image (or (H, W) init) is taken as a batch of one.  The deserialized
    `jax.export.Exported` is `fn.exported`.
    """
    exported = jax.export.deserialize(bytearray(pathlib.Path(os.fspath(path)).read_bytes()))
    names = _NAMES.get(len(exported.in_avals))
    if names is None:
        raise ValueError(f"path {path} holds a program with {len(exported.in_avals)} inputs, not a stereo model's")
    fn = _caller(names, [a.shape for a in exported.in_avals], exported.call)
    fn.exported = exported
    return fn


def _subgraphs(node):
    for attribute in node.attribute:
        if attribute.HasField("g"):
            yield attribute.g
        yield from attribute.graphs


def drop_unused_initializers(graph) -> set[str]:
    """Remove, in `graph` and every subgraph (an ONNX `Loop` body), the initializers no node reads: jax2onnx
    leaves some, and onnxruntime warns about each one when it loads the graph.  Returns the names `graph` and
    its subgraphs read (a subgraph may read its outer graphs' values)."""
    used = {name for node in graph.node for name in node.input}
    used |= {output.name for output in graph.output}
    for node in graph.node:
        for subgraph in _subgraphs(node):
            used |= drop_unused_initializers(subgraph)
    kept = [init for init in graph.initializer if init.name in used]
    if len(kept) != len(graph.initializer):
        del graph.initializer[:]
        graph.initializer.extend(kept)
    return used


def to_onnx(model, path, *, height: int, width: int, iters: int, batch: int = 1, warm_start: bool = False,
            opset: int = 23) -> pathlib.Path:
    """Write the model's disparity program as an ONNX graph (through `jax2onnx`; extra `[export]`).

    Arguments as `export_stablehlo`; `opset` the ONNX opset.  The graph's inputs are named as in the module
    doc, its output `disparity` (N, H, W) float32.  Returns the path written (one self-contained file, the
    initializers no node reads left out).
    Raises ValueError for a bfloat16 model: jax2onnx 0.17.1 writes its refinement `Loop` with float32
    outputs declared bfloat16, which onnxruntime refuses to load (the `jax.export` artifact has no such limit).
    """
    from jax2onnx import to_onnx as convert  # optional dependency: the [export] extra

    if model.compute_dtype != "float32":  # resolved when the model was made
        raise ValueError(f"model must compute in float32 for ONNX, got compute_dtype={model.compute_dtype!r} "
                         "(jax2onnx's bfloat16 Loop graph does not load in onnxruntime)")
    specs = input_specs(model, height=height, width=width, batch=batch, warm_start=warm_start)
    fn = _positional(model, check_positive_int(iters, "iters"), warm_start)
    # trace here (no jax2onnx patches active), then convert the primitives of the jaxpr
    closed = jax.make_jaxpr(fn)(*specs.values())
    flat = lambda *arrays: jax.core.eval_jaxpr(closed.jaxpr, closed.consts, *arrays)[0]
    proto = convert(flat, list(specs.values()), input_names=list(specs), output_names=[OUTPUT_NAME],
                    model_name=type(model).__name__, opset=check_positive_int(opset, "opset"))
    drop_unused_initializers(proto.graph)
    return write_atomically(path, proto.SerializeToString())


def load_onnx(path, *, threads: int | None = None) -> Callable:
    """An onnxruntime (CPU) callable `fn(*images[, init]) -> (N, H, W)` numpy disparity from a `to_onnx` file.

    Inputs as `load_exported`'s callable takes them.  `threads`: intra-op threads (default: onnxruntime's
    choice).  The session is `fn.session`.
    """
    import onnxruntime  # optional dependency: the [export] extra

    options = onnxruntime.SessionOptions()
    if threads is not None:
        options.intra_op_num_threads = check_positive_int(threads, "threads")
    session = onnxruntime.InferenceSession(os.fspath(path), options, providers=["CPUExecutionProvider"])
    inputs = session.get_inputs()
    names = tuple(i.name for i in inputs)
    fn = _caller(names, [i.shape for i in inputs],
                 lambda *values: session.run([OUTPUT_NAME], dict(zip(names, values)))[0])
    fn.session = session
    return fn

