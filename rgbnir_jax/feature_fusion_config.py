"""`FeatureFusionConfig`: the RGB-NIR feature-fusion stereo network (the release's `RAFTStereoFusion`)."""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from rgbnir_jax.config import RAFTStereoConfig
from rgbnir_jax.fusion.attention import canonical_fusion_name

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
      fusion: the feature fusion, one of `rgbnir_jax.fusion.attention.FUSIONS` (`bAFF` is the released one).
      shared_fusion: the release's name for "NIR goes through the same feature encoder `fnet` as RGB"; when
        False a second encoder `fnet_nir` encodes NIR.
      schedule: the ordered correlation volumes each iteration runs one GRU update from, out of
        `fusion`, `nir`, `rgb`; ("fusion", "nir") is the paper's choice (release option "Nir").
      valid_iters: iterations at inference when the caller does not say (12, so 24 GRU updates by default).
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
        if not isinstance(mapping, Mapping):
            mapping = vars(mapping)
        names = {field.name for field in dataclasses.fields(cls)}
        kwargs = {key: value for key, value in mapping.items() if key in names}
        option = mapping.get("alter_option")
        if option is not None and "schedule" not in kwargs:
            if option not in ALTER_OPTIONS:
                raise ValueError(f"alter_option must be one of {tuple(ALTER_OPTIONS)}, got {option!r}")
            kwargs["schedule"] = ALTER_OPTIONS[option]
        return cls(**kwargs)

    def replace(self, **changes) -> "FeatureFusionConfig":
        return dataclasses.replace(self, **changes)

    def raft_config(self) -> RAFTStereoConfig:
        """The RAFT-Stereo part (for starting from a RAFT-Stereo checkpoint)."""
        base = {f.name for f in dataclasses.fields(RAFTStereoConfig)}
        return RAFTStereoConfig(**{k: getattr(self, k) for k in base if k != "valid_iters"})
