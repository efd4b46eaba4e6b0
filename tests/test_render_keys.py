"""The renderer's and the built-in sequence's keys come from one small program each, with the values of the
eager random-number steps they replace (the frames stay bit-identical)."""

from __future__ import annotations

import jax
import numpy as np

from acquisition.synthetic.render import _split_key
from rgbnir_jax.evaluation.sequence import _frame_key


def _bits(key) -> np.ndarray:
    return np.asarray(key if key.dtype == np.uint32 else jax.random.key_data(key))  # a raw key is its bits


def test_the_frame_key_is_the_eager_chain():
    for seed, scene, condition in ((0, 0, 0), (0, 3, 2), (7, 1, 3), (123456, 15, 1)):
        eager = jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), scene), condition)
        np.testing.assert_array_equal(_bits(_frame_key(seed, scene, condition)), _bits(eager))
    assert not np.array_equal(_bits(_frame_key(0, 1, 0)), _bits(_frame_key(0, 0, 1)))


def test_the_split_is_the_eager_split():
    for key in (jax.random.key(0), jax.random.key(5), jax.random.PRNGKey(3)):
        light, noise = _split_key(key)
        eager = jax.random.split(key)
        np.testing.assert_array_equal(_bits(light), _bits(eager[0]))
        np.testing.assert_array_equal(_bits(noise), _bits(eager[1]))
