"""`convex_upsample` is rematerialised (its backward recomputes the softmax): same values and gradients."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rgbnir_jax.models.upsample import convex_upsample
from tolerance import assert_close


def _plain(flow, mask, factor):
    n, h, w = flow.shape
    weights = jax.nn.softmax(mask.reshape(n, h, w, 9, factor, factor), axis=3)
    padded = jnp.pad(factor * flow, ((0, 0), (1, 1), (1, 1)))
    patches = jnp.stack([padded[:, dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)], axis=-1)
    up = jnp.einsum("nhwkij,nhwk->nhiwj", weights, patches, precision=jax.lax.Precision.HIGHEST)
    return up.reshape(n, h * factor, w * factor)


def test_values_and_gradients_match_plain():
    rng = np.random.default_rng(0)
    flow = jnp.asarray(rng.standard_normal((2, 5, 7)).astype(np.float32))
    mask = jnp.asarray(rng.standard_normal((2, 5, 7, 9 * 16)).astype(np.float32))
    assert_close(convex_upsample(flow, mask, 4), _plain(flow, mask, 4))
    loss = lambda f: (lambda a, b: jnp.sum(jnp.sin(f(a, b, 4))))
    ours = jax.jit(jax.grad(loss(convex_upsample), argnums=(0, 1)))(flow, mask)
    ref = jax.jit(jax.grad(loss(_plain), argnums=(0, 1)))(flow, mask)
    for a, b in zip(ours, ref):
        assert_close(a, b)
