"""The authors' PyTorch release's feature-fusion train step, timed as the training benchmark times ours.

Set `RGBNIR_RELEASE_SRC` to a clone of `divisonofficer/Pixel_aligned_RGB_NIR_Stereo` (torch installed) and
`python -m rgbnir_jax.bench --areas training` adds a `release_train_step_*` row before each of our
feature-fusion rows, so the two run back to back on the same machine.  Its `net/` package is imported from
that clone at run time; nothing of it is copied here.

What the row runs (the release's own code, configured as our benchmark's `configs/feature_fusion.py` case):
`net.feature_fusion.RAFTStereoFusion` with hidden dims 128 x 3, 3 GRU levels, n_downsample 2, bAFF fusion
shared between RGB and NIR (`shared_fusion`), batch-norm context, `corr_implementation="reg"` with 4 levels of
radius 4, `alter_option="Nir"` (the fused volume, then the NIR one) and `freeze_backbone = ["Extractor",
"BatchNorm", "Updater"]`; `train()` then `freeze_raft()`; AdamW (lr 1e-5, weight decay 1e-4) over the
parameters that still require gradients; the loss is RAFT-Stereo's sequence loss (gamma 0.9, L1 against
the negated disparity over all 2 x iters predictions); gradient clipping at 1.0; batch 1 of random images,
fresh weights, float32 (the release's `mixed_precision` is `torch.cuda.amp.autocast`, a no-op on a CPU).
"""

from __future__ import annotations

import os
import pathlib
import sys
import types

import numpy as np

ENV = "RGBNIR_RELEASE_SRC"


def release_source() -> pathlib.Path | None:
    """The release clone named by `RGBNIR_RELEASE_SRC`, if it holds `net/feature_fusion.py`, else None."""
    src = os.environ.get(ENV)
    if not src:
        return None
    path = pathlib.Path(src).expanduser()
    if not (path / "net" / "feature_fusion.py").is_file():
        raise ValueError(f"{ENV}={src!r}: no net/feature_fusion.py there (a clone of "
                         "divisonofficer/Pixel_aligned_RGB_NIR_Stereo is expected)")
    return path


def release_step_setup(src: pathlib.Path, h: int, w: int, iters: int, seed: int = 0):
    """`setup()` for `Case`: (one train step of the release as a callable, ())."""

    def setup():
        import torch

        if str(src) not in sys.path:
            sys.path.insert(0, str(src))
        from net.feature_fusion import RAFTStereoFusion

        args = types.SimpleNamespace(
            hidden_dims=[128] * 3, n_gru_layers=3, n_downsample=2, shared_backbone=False, shared_fusion=True,
            fusion="bAFF", context_norm="batch", corr_levels=4, corr_radius=4, corr_implementation="reg",
            slow_fast_gru=False, mixed_precision=False, alter_option="Nir",
            freeze_backbone=["Extractor", "BatchNorm", "Updater"])
        torch.manual_seed(seed)
        model = RAFTStereoFusion(args)
        model.train()
        model.freeze_raft()
        params = [p for p in model.parameters() if p.requires_grad]
        opt = torch.optim.AdamW(params, lr=1e-5, weight_decay=1e-4)
        rng = np.random.default_rng(seed)
        rgb = torch.from_numpy(rng.integers(0, 256, (1, 3, h, w)).astype(np.float32))
        nir = torch.from_numpy(rng.integers(0, 256, (1, 1, h, w)).astype(np.float32))
        disparity = torch.from_numpy(rng.uniform(0, 64, (1, 1, h, w)).astype(np.float32))

        def step():
            preds = model(rgb, torch.roll(rgb, -8, 3), nir, torch.roll(nir, -8, 3), iters=iters)
            n = len(preds)
            loss = sum(0.9 ** (n - i - 1) * (p + disparity).abs().mean() for i, p in enumerate(preds))
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()
            return float(loss.detach())

        return step, ()

    return setup
