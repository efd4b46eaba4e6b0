"""The architectures: `RAFTStereoConfig` (the reference's argument names), `FeatureFusionConfig` (the release's)
and `HSVNetConfig` (the image fusion's encoder)."""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from rgbnir_jax.models.attention import canonical_fusion_name

NORMS = ("batch", "instance", "group", "none")
CORR_IMPLEMENTATIONS = ("reg", "alt", "reg_cuda", "alt_cuda")


@dataclasses.dataclass(frozen=True)
class RAFTStereoConfig:
    """Architecture of RAFT-Stereo (princeton-vl/RAFT-Stereo, `train_stereo.py` arguments).

    The defaults are the released standard checkpoints (`raftstereo-sceneflow.pth`, `-eth3d.pth`,
    `-middlebury.pth`); `RAFTStereoConfig.realtime()` is `raftstereo-realtime.pth`.

    Attributes:
      hidden_dims: GRU hidden (and context) channels per level, listed like the reference (index 0 is the
        coarsest level's input width; all released models use 128 everywhere).
      n_downsample: the features live at 1/2**n_downsample of the input resolution.
      n_gru_layers: number of GRU levels (1 to 3) at 1/2**n, 1/2**(n+1), 1/2**(n+2).
      shared_backbone: the context encoder's trunk also makes the matching features (realtime model).
      slow_fast_gru: run the coarse GRUs alone before each full update.
      corr_levels: levels of the correlation pyramid.
      corr_radius: taps on each side of the current match, per level.
      context_norm: normalisation of the context encoder: batch, instance, group or none.
      corr_implementation: the reference's choice of correlation kernel; every choice computes the same
        values here, it is kept so that reference argument sets round-trip.
      valid_iters: refinement iterations used at inference when the caller does not say.
    """

    hidden_dims: tuple[int, ...] = (128, 128, 128)
    n_downsample: int = 2
    n_gru_layers: int = 3
    shared_backbone: bool = False
    slow_fast_gru: bool = False
    corr_levels: int = 4
    corr_radius: int = 4
    context_norm: str = "batch"
    corr_implementation: str = "reg"
    valid_iters: int = 32

    def __post_init__(self):
        object.__setattr__(self, "hidden_dims", tuple(int(d) for d in self.hidden_dims))
        if len(self.hidden_dims) != 3:
            raise ValueError(f"hidden_dims must list 3 widths like the reference, got {self.hidden_dims}")
        if not 1 <= self.n_gru_layers <= 3:
            raise ValueError(f"n_gru_layers must be 1, 2 or 3, got {self.n_gru_layers}")
        if not 0 <= self.n_downsample <= 3:
            raise ValueError(f"n_downsample must be 0..3, got {self.n_downsample}")
        if self.context_norm not in NORMS:
            raise ValueError(f"context_norm must be one of {NORMS}, got {self.context_norm!r}")
        if self.corr_implementation not in CORR_IMPLEMENTATIONS:
            raise ValueError(
                f"corr_implementation must be one of {CORR_IMPLEMENTATIONS}, got {self.corr_implementation!r}")
        if self.corr_levels < 1 or self.corr_radius < 0:
            raise ValueError(f"corr_levels must be >= 1 and corr_radius >= 0, got {self.corr_levels}, "
                             f"{self.corr_radius}")

    @property
    def downsample_factor(self) -> int:
        """Pixels of input per pixel of the feature maps (2**n_downsample)."""
        return 2 ** self.n_downsample

    @classmethod
    def realtime(cls) -> "RAFTStereoConfig":
        """The configuration of `raftstereo-realtime.pth` (7 iterations at test time)."""
        return cls(shared_backbone=True, n_downsample=3, n_gru_layers=2, slow_fast_gru=True, valid_iters=7)

    @classmethod
    def from_reference_args(cls, mapping: Mapping[str, Any] | Any) -> "RAFTStereoConfig":
        """Build from the reference's arguments (a dict or an `argparse.Namespace`); other keys are ignored."""
        return cls(**_known_args(cls, mapping))

    def replace(self, **changes) -> "RAFTStereoConfig":
        return dataclasses.replace(self, **changes)


def _known_args(cls, mapping) -> dict:
    """The entries of `mapping` (a dict or an `argparse.Namespace`) that name fields of `cls`."""
    mapping = mapping if isinstance(mapping, Mapping) else vars(mapping)
    names = {field.name for field in dataclasses.fields(cls)}
    return {key: value for key, value in mapping.items() if key in names}


VOLUMES = ("fusion", "nir", "rgb")

# The release's `alter_option` -> the ordered correlation volumes each iteration updates from
# (`net/feature_fusion.py`: every option but Origin uses the fused volume, every option but Fusion the NIR one,
# and only Origin and Mixed the RGB one).
ALTER_OPTIONS = {
    "Fusion": ("fusion",),
    "Origin": ("nir", "rgb"),
    "Nir": ("fusion", "nir"),
    "Mixed": ("fusion", "nir", "rgb"),
}


@dataclasses.dataclass(frozen=True)
class FeatureFusionConfig(RAFTStereoConfig):
    """RAFT-Stereo's fields plus the fusion's.

    Attributes (beyond `RAFTStereoConfig`'s):
      fusion: one of `rgbnir_jax.models.attention.FUSIONS` (`bAFF` is the released one).
      shared_fusion: NIR goes through RGB's feature encoder `fnet` (the release's name); False: a second `fnet_nir`.
      schedule: the ordered correlation volumes (`fusion`, `nir`, `rgb`) each iteration runs one GRU update
        from; ("fusion", "nir") is the paper's (release option "Nir").
      valid_iters: iterations at inference when the caller does not say (12: 24 GRU updates).
    The release's `shared_backbone` branch uses a module it never builds, so it is refused here.
    """

    fusion: str = "bAFF"
    shared_fusion: bool = True
    schedule: tuple[str, ...] = ("fusion", "nir")
    valid_iters: int = 12

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "fusion", canonical_fusion_name(self.fusion))
        schedule = (self.schedule,) if isinstance(self.schedule, str) else tuple(self.schedule)
        if not schedule or any(v not in VOLUMES for v in schedule):
            raise ValueError(f"schedule must be a non-empty sequence of {VOLUMES}, got {self.schedule!r}")
        object.__setattr__(self, "schedule", schedule)
        if self.shared_backbone:
            raise ValueError("shared_backbone=True is not supported by the feature-fusion model (the release's "
                             "branch for it references a layer it never creates)")

    @property
    def volumes(self) -> tuple[str, ...]:
        """The distinct volumes the schedule needs, in first-use order."""
        return tuple(dict.fromkeys(self.schedule))

    @classmethod
    def from_reference_args(cls, mapping: Mapping[str, Any] | Any) -> "FeatureFusionConfig":
        """Build from the release's arguments (dict or `argparse.Namespace`); unrelated keys are ignored.

        `alter_option` (Fusion / Origin / Nir / Mixed) sets `schedule` (an explicit `schedule` wins);
        `fusion`, `shared_fusion` and the RAFT-Stereo arguments keep their names.
        """
        kwargs = _known_args(cls, mapping)
        option = (mapping if isinstance(mapping, Mapping) else vars(mapping)).get("alter_option")
        if option is not None and "schedule" not in kwargs:
            if option not in ALTER_OPTIONS:
                raise ValueError(f"alter_option must be one of {tuple(ALTER_OPTIONS)}, got {option!r}")
            kwargs["schedule"] = ALTER_OPTIONS[option]
        return cls(**kwargs)


ENCODER_NORMS = ("instance", "batch")


@dataclasses.dataclass(frozen=True)
class HSVNetConfig:
    """Architecture of HSVNet, the learned image fusion (`rgbnir_jax.models.hsvnet`).

    Attributes:
      encoder_norm: the normalisation in the encoder's stem and residual blocks.  "instance" (the default):
        the paper's (its supplement's encoder table), as in RAFT-Stereo's `fnet`, whose weights the paper starts
        from; without affine parameters (PyTorch's default), so the encoder's only tensors are its 16
        convolutions and with `fnet`'s it computes `fnet`'s features.  "batch": the release's class
        (net/image_fusion.py), which its `model_image_fusion.pth` and this project's demo weights need; files
        saved before this field existed hold it.
    """

    encoder_norm: str = "instance"

    def __post_init__(self):
        if self.encoder_norm not in ENCODER_NORMS:
            raise ValueError(f"encoder_norm must be one of {ENCODER_NORMS}, got {self.encoder_norm!r}")

    @property
    def n_downsample(self) -> int:
        """HSVNet's features live at 1/4 of the input resolution (its encoder's `downsample=2`)."""
        return 2

    def replace(self, **changes) -> "HSVNetConfig":
        return dataclasses.replace(self, **changes)
