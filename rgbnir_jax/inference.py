"""The inference API: `StereoModel.disparity / .predictions` and `make_disparity_fn` for own parameters."""

from __future__ import annotations

import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from rgbnir_jax.config import RAFTStereoConfig
from rgbnir_jax.models.raft_stereo import RAFTStereo, raft_stereo_forward
from rgbnir_jax.padding import crop, pad_images
from rgbnir_jax.validation import as_image_batch, check_iters, check_same_shape, parse_compute_dtype

PAD_DIVISOR = 32  # the reference demo's `InputPadder(divis_by=32)`


def make_disparity_fn(config: RAFTStereoConfig, iters: int, *, compute_dtype: Any = "float32",
                      all_predictions: bool = False) -> Callable[[Any, jax.Array, jax.Array], jax.Array]:
    """A jitted pure `fn(variables, left, right) -> disparity` for callers who hold their own parameters.

    `left`, `right`: (N, H, W, 3), uint8 or float in 0..255, any H and W (edge-padded to multiples of 32,
    split evenly, and cropped back).  Returns float32 positive disparity in pixels (= -flow): (N, H, W), or
    (iters, N, H, W) with `all_predictions`.  Values are not checked inside (they cannot be under `jit`);
    `StereoModel` validates before calling.  Compiles once per input shape; the same function (and its
    compilations) is returned for equal arguments.
    """
    iters = check_iters(iters)
    dtype_name = jnp.dtype(parse_compute_dtype(compute_dtype)).name
    return _compiled_disparity_fn(config, iters, dtype_name, bool(all_predictions))


@functools.lru_cache(maxsize=32)
def _compiled_disparity_fn(config: RAFTStereoConfig, iters: int, dtype_name: str, all_predictions: bool):
    """One jitted function per architecture and setting, shared by every model (and its compile cache)."""
    model = RAFTStereo(config, dtype=jnp.dtype(dtype_name))

    @jax.jit
    def disparity_fn(variables, left, right):
        if left.ndim != 4 or left.shape != right.shape or left.shape[-1] != 3:
            raise ValueError(f"left and right must both be (N, H, W, 3), got {left.shape} and {right.shape}")
        images, pads = pad_images(jnp.concatenate([left, right], 0).astype(jnp.float32), PAD_DIVISOR)
        image1, image2 = jnp.split(images, 2, axis=0)
        _, flow_up = raft_stereo_forward(model, variables, image1, image2, iters,
                                         all_predictions=all_predictions)
        return -crop(flow_up, pads)

    return disparity_fn


class StereoModel:
    """A RAFT-Stereo network with its variables; returned by `rgbnir_jax.load_stereo_model`.

    Attributes:
      config: the `RAFTStereoConfig`.
      variables: `{'params': ..., 'batch_stats': ...}` (float32 arrays; the PyTorch names, see
        `rgbnir_jax.checkpoint`).
      compute_dtype: 'float32' or 'bfloat16' (the correlation volume stays float32 either way).
    """

    def __init__(self, config: RAFTStereoConfig, variables: Any, compute_dtype: Any = "float32"):
        self.config = config
        self.variables = variables
        self.compute_dtype = jnp.dtype(parse_compute_dtype(compute_dtype)).name
        self._fns: dict[tuple[int, bool], Callable] = {}

    def _fn(self, iters: int, all_predictions: bool) -> Callable:
        key = (iters, all_predictions)
        if key not in self._fns:
            self._fns[key] = make_disparity_fn(self.config, iters, compute_dtype=self.compute_dtype,
                                               all_predictions=all_predictions)
        return self._fns[key]

    def _inputs(self, left, right):
        left = as_image_batch(left, "left")
        right = as_image_batch(right, "right")
        check_same_shape(left, right, "left", "right")
        # One dtype into the compiled program, so uint8 and float inputs share it.
        return jnp.asarray(left, jnp.float32), jnp.asarray(right, jnp.float32)

    def disparity(self, left, right, iters: int | None = None) -> jax.Array:
        """Disparity of the left view, float32 (N, H, W), positive, in pixels.

        Args:
          left, right: rectified views, (N, H, W, 3) or (H, W, 3), uint8 or float in 0..255, any size.
          iters: refinement iterations (default: the configuration's `valid_iters`, 32 for the standard
            model); only the last is upsampled.
        """
        iters = check_iters(self.config.valid_iters if iters is None else iters)
        left, right = self._inputs(left, right)
        return self._fn(iters, False)(self.variables, left, right)

    def predictions(self, left, right, iters: int | None = None) -> jax.Array:
        """Every iteration's upsampled disparity: float32 (iters, N, H, W)."""
        iters = check_iters(self.config.valid_iters if iters is None else iters)
        left, right = self._inputs(left, right)
        return self._fn(iters, True)(self.variables, left, right)

    def save(self, path) -> None:
        """Write the variables as an orbax checkpoint directory (`load_stereo_model(path)` reads it)."""
        from rgbnir_jax.checkpoint import save_variables

        save_variables(path, self.variables)

    def __repr__(self) -> str:
        n = sum(x.size for x in jax.tree_util.tree_leaves(self.variables.get("params", {})))
        return f"StereoModel({self.config}, compute_dtype={self.compute_dtype!r}, {n / 1e6:.2f}M parameters)"


@functools.lru_cache(maxsize=16)
def variable_shapes(config: RAFTStereoConfig) -> Any:
    """The variables' structure (`jax.ShapeDtypeStruct` leaves) for `config`, without computing anything."""
    model = RAFTStereo(config)
    size = 2 ** (config.n_downsample + 3)
    x = jnp.zeros((1, size, size, 3), jnp.float32)
    return jax.eval_shape(model.init, jax.random.PRNGKey(0), x, x)


def init_variables(config: RAFTStereoConfig, seed: int = 0) -> Any:
    """Freshly initialised variables for `config`, drawn like the reference's initialisation.

    Encoder convolutions get He-normal weights (fan-out, as `nn.init.kaiming_normal_(mode='fan_out')` in
    the reference's encoders); every other convolution PyTorch's default, uniform in +-1/sqrt(fan_in) for
    weights and biases; norms start at scale 1, bias 0, running mean 0 and variance 1.  Leaves are filled
    one by one from the traced structure, so nothing large is compiled.
    """
    leaves, treedef = jax.tree_util.tree_flatten_with_path(variable_shapes(config))
    rng = np.random.default_rng(seed)
    values = []
    kernels = {}
    for path, spec in leaves:
        names = [str(getattr(k, "key", k)) for k in path]
        leaf, module = names[-1], "/".join(names[1:-1])
        if leaf == "kernel":
            kh, kw, cin, cout = spec.shape
            if names[1] in ("fnet", "cnet", "conv2"):
                std = (2.0 / (kh * kw * cout)) ** 0.5
                value = std * rng.standard_normal(spec.shape, np.float32)
            else:
                bound = 1.0 / (kh * kw * cin) ** 0.5
                value = rng.uniform(-bound, bound, spec.shape).astype(np.float32)
            kernels[module] = kh * kw * cin
        elif leaf == "bias" and names[0] == "params" and module in kernels and names[1] not in ("fnet", "cnet"):
            bound = 1.0 / kernels[module] ** 0.5
            value = rng.uniform(-bound, bound, spec.shape).astype(np.float32)
        elif leaf in ("scale", "var"):
            value = np.ones(spec.shape, np.float32)
        else:
            value = np.zeros(spec.shape, np.float32)
        values.append(jnp.asarray(value))
    return jax.tree_util.tree_unflatten(treedef, values)
