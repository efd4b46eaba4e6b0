"""A digest of a checkpoint's tensors: stored by `save_variables`, checked on every load, and what `eval.py`
records of each model to know that a rerun used the same weights.  It is computed over the tensors as the
loaders read them back, so it is the same for an `.npz`, a `.safetensors` file and an orbax directory of one
model, and any flipped byte in a stored array changes it.
"""

from __future__ import annotations

import hashlib
from typing import Any, Mapping

import numpy as np

DIGEST_KEY = "digest"  # in the metadata `save_variables` stores
ALGORITHM = "sha256"


class CheckpointCorruptError(ValueError):
    """A checkpoint's stored tensors differ from the digest written with them (damaged on disk or in transit)."""


def tensor_digest(tensors: Mapping[str, Any]) -> str:
    """`sha256:<hex>` of the named tensors: names, dtypes, shapes and values (order-independent)."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        value = np.ascontiguousarray(np.asarray(tensors[name]))
        h.update(f"{name}\0{value.dtype.str}\0{value.shape}\0".encode())
        h.update(value.tobytes())
    return f"{ALGORITHM}:{h.hexdigest()}"


def check_tensor_digest(tensors: Mapping[str, Any], metadata: Mapping[str, Any], what: str) -> None:
    """Raise `CheckpointCorruptError` naming `what` when `metadata` holds a digest the tensors do not have.

    Checkpoints without a digest (other tools', or saved before digests were written) are not checked.
    """
    expected = metadata.get(DIGEST_KEY)
    if not expected:
        return
    actual = tensor_digest(tensors)
    if actual != expected:
        raise CheckpointCorruptError(
            f"{what} is damaged: its tensors' digest is {actual[:19]}..., the one saved with them "
            f"{str(expected)[:19]}...; the file changed after it was written (copy it again or re-save it)")
