"""What the experiment commands record in their output folder and compare on a rerun: a training config's
settings and the differences between two records, one line each (a rerun with other settings names them)."""

from __future__ import annotations

import json

from rgbnir_jax.evaluation.resume import changed_leaves

__all__ = ["config_settings", "differences"]


def config_settings(config) -> dict:
    """A training config as JSON-able settings, without `progress` (which does not change numbers)."""
    settings = json.loads(config.to_json_best_effort())
    settings.pop("progress", None)
    return settings


def differences(old, new, prefix: str = "") -> list[str]:
    """`prefixkey.path: old -> new` for every leaf where two nested dicts differ (`changed_leaves`)."""
    return [f"{(prefix + '.'.join(map(str, path))).rstrip('.')}: {o!r} -> {n!r}"
            for path, o, n in changed_leaves(old, new)]
