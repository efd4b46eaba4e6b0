"""The authors' PyTorch release's feature-fusion train step, timed as the training benchmark times ours.

Set `RGBNIR_RELEASE_SRC` to a clone of `divisonofficer/Pixel_aligned_RGB_NIR_Stereo` (torch installed) and
`python -m benchmarks --areas training` adds a `release_train_step_*` row before each of our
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

The other two training tasks' references, with `RGBNIR_RAFT_STEREO_SRC` set to a clone of
`princeton-vl/RAFT-Stereo`:
- RAFT-Stereo fine-tuning: `train_stereo.py`'s step: `RAFTStereo` (hidden 128 x 3, n_downsample 2, batch-norm
  context, "reg" correlation), `train()` then `freeze_bn()`, AdamW (2e-4, weight decay 1e-5, eps 1e-8) with
  its OneCycleLR, `sequence_loss` (gamma 0.9 ** (15 / (n - 1)) over the n predictions, valid pixels), clip 1.0.
- image fusion (both clones): the release's `train_model/ddp_hsv_color.py` step: `net.image_fusion.HSVNet` on
  the stereo pair in one batch, that RAFT-Stereo on the fused pair; frozen: the whole RAFT-Stereo, HSVNet's
  encoder and every batch norm; loss the sequence loss plus 150 x the photometric loss to the clean RGB
  (monodepth2's 0.85 SSIM + 0.15 L1, the release's `SelfLoss.compute_reprojection_loss`); Adam (AdamW
  without decay) at 1e-6 over the rest, clip 1.0.  The script itself imports modules the release does not
  ship (`hsvfusion`, `train_fusion`), so the row rebuilds its step from the shipped `net/` and RAFT-Stereo.
"""

from __future__ import annotations

import os
import pathlib
import sys
import types

import numpy as np

ENV = "RGBNIR_RELEASE_SRC"
RAFT_STEREO_ENV = "RGBNIR_RAFT_STEREO_SRC"


def _clone(env: str, marker: str, repo: str) -> pathlib.Path | None:
    """The clone named by the environment variable `env`, if it holds `marker`; None when `env` is unset."""
    src = os.environ.get(env)
    if not src:
        return None
    path = pathlib.Path(src).expanduser()
    if not (path / marker).is_file():
        raise ValueError(f"{env}={src!r}: no {marker} there (a clone of {repo} is expected)")
    return path


def release_source() -> pathlib.Path | None:
    """The release clone named by `RGBNIR_RELEASE_SRC`, if it holds `net/feature_fusion.py`, else None."""
    return _clone(ENV, "net/feature_fusion.py", "divisonofficer/Pixel_aligned_RGB_NIR_Stereo")


def raft_stereo_source() -> pathlib.Path | None:
    """The princeton-vl/RAFT-Stereo clone named by `RGBNIR_RAFT_STEREO_SRC`, if it holds core/raft_stereo.py."""
    return _clone(RAFT_STEREO_ENV, "core/raft_stereo.py", "princeton-vl/RAFT-Stereo")


def _import_from(src: pathlib.Path, module: str, name: str):
    if str(src) not in sys.path:
        sys.path.insert(0, str(src))
    return getattr(__import__(module, fromlist=[name]), name)


def _raft_stereo(src: pathlib.Path, seed: int):
    import torch

    RAFTStereo = _import_from(src, "core.raft_stereo", "RAFTStereo")
    args = types.SimpleNamespace(hidden_dims=[128] * 3, corr_implementation="reg", shared_backbone=False,
                                 corr_levels=4, corr_radius=4, n_downsample=2, context_norm="batch",
                                 slow_fast_gru=False, n_gru_layers=3, mixed_precision=False)
    torch.manual_seed(seed)
    model = RAFTStereo(args)
    model.train()
    model.freeze_bn()
    return model


def _sequence_loss(preds, flow):
    """RAFT-Stereo's `sequence_loss` with every pixel valid: gamma adjusted to the number of predictions."""
    n = len(preds)
    gamma = 0.9 ** (15 / (n - 1))
    return sum(gamma ** (n - i - 1) * (p - flow).abs().mean() for i, p in enumerate(preds))


def _images(h: int, w: int, seed: int):
    import torch

    rng = np.random.default_rng(seed)
    rgb = torch.from_numpy(rng.integers(0, 256, (1, 3, h, w)).astype(np.float32))
    nir = torch.from_numpy(rng.integers(0, 256, (1, 1, h, w)).astype(np.float32))
    flow = torch.from_numpy(-rng.uniform(0, 64, (1, 1, h, w)).astype(np.float32))
    return rgb, nir, flow


def _train_step(loss_fn, opt, params, sched=None):
    """One optimiser step as the references' trainers take it: backward, clip the norm at 1.0, step."""
    import torch

    def step():
        loss = loss_fn()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        if sched is not None:
            sched.step()
        return float(loss.detach())

    return step


def raft_stereo_step_setup(src: pathlib.Path, h: int, w: int, iters: int, seed: int = 0):
    """`setup()` for `Case`: one princeton-vl `train_stereo.py` step on a random pair, as a callable."""

    def setup():
        import torch

        model = _raft_stereo(src, seed)
        opt = torch.optim.AdamW(model.parameters(), lr=2e-4, weight_decay=1e-5, eps=1e-8)
        sched = torch.optim.lr_scheduler.OneCycleLR(opt, 2e-4, 100_100, pct_start=0.01, cycle_momentum=False,
                                                    anneal_strategy="linear")
        rgb, _, flow = _images(h, w, seed)
        loss = lambda: _sequence_loss(model(rgb, torch.roll(rgb, -8, 3), iters=iters), flow)
        return _train_step(loss, opt, list(model.parameters()), sched), ()

    return setup


def _photometric(pred, target):
    """monodepth2's reprojection loss (the release's `SelfLoss`): 0.85 SSIM (3 x 3 mean, reflection padding)
    + 0.15 L1, images in 0..1."""
    import torch.nn.functional as F

    c1, c2 = 0.01 ** 2, 0.03 ** 2
    x, y = F.pad(pred, (1, 1, 1, 1), mode="reflect"), F.pad(target, (1, 1, 1, 1), mode="reflect")
    mx, my = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sx, sy = F.avg_pool2d(x * x, 3, 1) - mx * mx, F.avg_pool2d(y * y, 3, 1) - my * my
    sxy = F.avg_pool2d(x * y, 3, 1) - mx * my
    ssim = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sx + sy + c2))
    dssim = ((1 - ssim) / 2).clamp(0, 1).mean(1, True)
    return 0.85 * dssim + 0.15 * (target - pred).abs().mean(1, True)


def image_fusion_step_setup(src: pathlib.Path, stereo_src: pathlib.Path, h: int, w: int, iters: int,
                            seed: int = 0):
    """`setup()` for `Case`: one image-fusion step of the release (HSVNet through a frozen RAFT-Stereo)."""

    def setup():
        import torch

        stereo = _raft_stereo(stereo_src, seed)
        for p in stereo.parameters():
            p.requires_grad_(False)
        HSVNet = _import_from(src, "net.image_fusion", "HSVNet")
        fusion = HSVNet()
        fusion.train()
        fusion.freeze_bn()
        for p in fusion.encoder.parameters():
            p.requires_grad_(False)
        params = [p for p in fusion.parameters() if p.requires_grad]
        opt = torch.optim.AdamW(params, lr=1e-6, weight_decay=0.0)
        rgb, nir, flow = _images(h, w, seed)
        rgb_r, nir_r = torch.roll(rgb, -8, 3), torch.roll(nir, -8, 3)

        def loss():
            fused = fusion([rgb, rgb_r], [nir, nir_r])
            disparity_loss = _sequence_loss(stereo(fused[:1], fused[1:], iters=iters), flow)
            return disparity_loss + 150 * _photometric(fused / 255, torch.cat([rgb, rgb_r]) / 255).mean()

        return _train_step(loss, opt, params), ()

    return setup


def release_step_setup(src: pathlib.Path, h: int, w: int, iters: int, seed: int = 0):
    """`setup()` for `Case`: (one train step of the release as a callable, ())."""

    def setup():
        import torch

        RAFTStereoFusion = _import_from(src, "net.feature_fusion", "RAFTStereoFusion")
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
        rgb, nir, flow = _images(h, w, seed)

        def loss():  # the release's gamma 0.9, not adjusted to the number of predictions
            preds = model(rgb, torch.roll(rgb, -8, 3), nir, torch.roll(nir, -8, 3), iters=iters)
            return sum(0.9 ** (len(preds) - i - 1) * (p - flow).abs().mean() for i, p in enumerate(preds))

        return _train_step(loss, opt, params), ()

    return setup
