"""Checkpoints of a run with orbax: the `TrainState` and the data iterator's state, saved together under
`workdir/checkpoints/<step>`, the last `keep` kept.  Orbax writes into a temporary folder and renames it when
complete, so an interrupted save never leaves a half checkpoint that would be resumed from."""

from __future__ import annotations

import pathlib
from typing import Any

import jax
import orbax.checkpoint as ocp

__all__ = ["Checkpointer"]


class Checkpointer:
    """Periodic save / resume of `(state, data_state)` in `directory`."""

    def __init__(self, directory: str | pathlib.Path, *, keep: int = 3):
        self.directory = pathlib.Path(directory).absolute()
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False)
        self.manager = ocp.CheckpointManager(self.directory, options=options,
                                             item_names=("state", "data"))

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def save(self, step: int, state: Any, data_state: dict) -> None:
        """Save at `step` (blocking); the caller has checked that `state` is finite."""
        self.manager.save(int(step), args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                                             data=ocp.args.JsonSave(data_state)), force=True)
        self.manager.wait_until_finished()

    def restore(self, abstract_state: Any, step: int | None = None) -> tuple[Any, dict, int]:
        """The state (with `abstract_state`'s shapes, dtypes and shardings), the data state and the step."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {self.directory}")
        restored = self.manager.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(abstract_state), data=ocp.args.JsonRestore()))
        return restored["state"], dict(restored["data"]), int(step)

    def close(self) -> None:
        self.manager.close()


def abstract_like(tree: Any) -> Any:
    """`ShapeDtypeStruct`s (with shardings) of a concrete tree, as orbax's restore target."""
    return jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding), tree)
