"""Which render of a synthetic frame each pass over the training data reads, and how the pass reaches a source.

`RenderPolicy`: "per_epoch", a fresh render (lighting, exposure, noise) every pass (the paper's dynamic
augmentation), or "fixed", `renders_per_frame` renders reused in turn (the release's pre-rendered set,
`dataloader/augmentor.py` `SceneFlowConfig(augment_cnt=10)`).  Render r of frame f under seed s has the key
`render_key(s, f, r)`, as `python -m acquisition render` and `SceneFlowDataset` use it, so a render is the same
on the fly and on disk.

The epoch protocol: a source whose items depend on the pass has `at_epoch(index, epoch)` (`source[i]` is
`at_epoch(i, 0)`); `read(source, index, epoch)` calls it, or `source[index]` for any other reader.
`make_pipeline` passes epoch = (the element's position in the repeated stream) // len(source), so training
resumes exactly from the position alone.
"""

from __future__ import annotations

import dataclasses

import jax

__all__ = ["RENDER_MODES", "RenderPolicy", "render_key", "read"]

RENDER_MODES = ("per_epoch", "fixed")


@dataclasses.dataclass(frozen=True)
class RenderPolicy:
    """`mode` "per_epoch" (a fresh render every pass: the paper) or "fixed" (`renders_per_frame` renders per
    frame, reused in turn: the release's pre-rendered set, 10 per frame)."""

    mode: str = "per_epoch"
    renders_per_frame: int = 10

    def __post_init__(self):
        if self.mode not in RENDER_MODES:
            raise ValueError(f"render mode must be one of {RENDER_MODES}, got {self.mode!r}")
        if int(self.renders_per_frame) != self.renders_per_frame or self.renders_per_frame < 1:
            raise ValueError(f"renders_per_frame must be a positive integer, got {self.renders_per_frame!r}")

    def render_index(self, epoch: int, variant: int = 0, variants: int = 1) -> int:
        """The render `epoch` reads of item `variant` of the `variants` a source lists per frame: `epoch *
        variants + variant`, modulo `renders_per_frame` under "fixed" (with variants = N every epoch lists
        all N, as the release's item list does)."""
        if epoch < 0 or not 0 <= variant < variants:
            raise ValueError(f"epoch {epoch} and variant {variant} of {variants} must be non-negative and in range")
        r = int(epoch) * int(variants) + int(variant)
        return r if self.mode == "per_epoch" else r % int(self.renders_per_frame)

    def describe(self) -> str:
        """One line for `train.py --check`."""
        if self.mode == "per_epoch":
            return "a fresh render per epoch (seed, epoch, frame): the paper's dynamic augmentation"
        return (f"{self.renders_per_frame} fixed renders per frame, epoch e reads render e mod "
                f"{self.renders_per_frame} (the release's pre-rendered set, augment_cnt = 10)")


def render_key(seed: int, frame_index: int, render: int) -> jax.Array:
    """The key of render `render` of frame `frame_index`: `fold_in(fold_in(key(seed), frame_index), render)`."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(int(seed)), int(frame_index)), int(render))


def read(source, index: int, epoch: int):
    """Item `index` of `source` as pass `epoch` sees it: `source.at_epoch(index, epoch)` where the source has
    it, else `source[index]` (readers whose items do not change between passes)."""
    at_epoch = getattr(source, "at_epoch", None)
    return at_epoch(int(index), int(epoch)) if at_epoch is not None else source[int(index)]
