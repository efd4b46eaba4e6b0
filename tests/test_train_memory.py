"""`rgbnir_jax.training.memory`: the heap handed back, the train step's compiler options, ahead-of-time compilation."""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgbnir_jax.training.memory import (TRAIN_STEP_CPU_OPTIONS, compile_step, release_free_heap,
                                        train_step_compiler_options)


def _rss_mib() -> float:
    with open("/proc/self/status") as f:
        return int(f.read().split("VmRSS:")[1].split()[0]) / 1024


def test_release_free_heap_returns_freed_pages():
    if not sys.platform.startswith("linux"):
        assert release_free_heap() in (True, False)
        return
    import ctypes

    libc = ctypes.CDLL("libc.so.6")
    libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]
    # many small blocks (below the mmap threshold, so they live on the heap), then all freed but the last
    blocks = [libc.malloc(64 * 1024) for _ in range(2048)]  # 128 MiB
    for b in blocks:
        ctypes.memset(b, 1, 64 * 1024)
    before = _rss_mib()
    for b in blocks[:-1]:
        libc.free(b)
    done = release_free_heap()
    after = _rss_mib()
    libc.free(blocks[-1])
    if done:  # glibc: the freed pages leave the resident set
        assert after < before - 64, (before, after)


def test_train_step_options_exist_and_change_no_number():
    """This jaxlib knows every option (an upgrade that drops one fails here, not in a user's run), and the
    step computes the same numbers with them."""
    x = jnp.asarray(np.random.default_rng(0).standard_normal((64, 48)), jnp.float32)

    def f(x):
        return jnp.tanh(x @ x.T).sum(axis=0) * jnp.exp(-x[:, 0])

    ours = jax.jit(f, compiler_options=TRAIN_STEP_CPU_OPTIONS)(x)
    np.testing.assert_allclose(np.asarray(ours), np.asarray(jax.jit(f)(x)), rtol=1e-6, atol=1e-6)
    assert train_step_compiler_options() == (TRAIN_STEP_CPU_OPTIONS if jax.default_backend() == "cpu" else None)


def test_compile_step_is_the_jitted_step_for_these_shapes():
    step = jax.jit(lambda state, batch: (state + batch.sum(0), (state * batch).sum()), donate_argnums=0)
    state, batch = jnp.arange(4.0), jnp.ones((3, 4))
    compiled = compile_step(step, state, batch)
    new_state, metric = compiled(jnp.arange(4.0), batch)
    np.testing.assert_array_equal(np.asarray(new_state), np.arange(4.0) + 3)
    assert float(metric) == 18.0
    with pytest.raises((TypeError, ValueError)):
        compiled(jnp.arange(4.0), jnp.ones((2, 4)))  # another batch shape is not this executable's
