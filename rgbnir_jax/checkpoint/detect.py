"""Which of the project's models a state dict holds, told by the keys that only that model has.

The models share module names (`fnet`, `cnet`, `update_block`; the same bAFF `fusion` in the feature-fusion model
and HSVNet), so only these prefixes tell them apart (`SIGNATURES`): RAFT-Stereo `cnet.conv1.` (the realtime
configuration also has `conv2.` and no `fnet.`), the feature-fusion model `conv_pyramid.` or `fnet_nir.`, HSVNet
`channel_reduction.` or `encoder.`.  These are the reference's names (`module.` removed), which `save_variables`
writes too.
"""

from __future__ import annotations

from typing import Any, Mapping

SIGNATURES = {"raft_stereo": ("cnet.conv1.",), "feature_fusion": ("conv_pyramid.", "fnet_nir."),
              "image_fusion": ("channel_reduction.", "encoder.")}
NAMES = {"raft_stereo": "RAFT-Stereo", "feature_fusion": "the RGB-NIR feature-fusion model",
         "image_fusion": "the HSVNet image-fusion model"}
LOADERS = {"raft_stereo": "load_stereo_model", "feature_fusion": "load_feature_fusion_model",
           "image_fusion": "load_image_fusion_model"}


def strip_module_prefix(state_dict: Mapping[str, Any]) -> dict[str, Any]:
    """Drop DataParallel's `module.` prefix where present."""
    return {(k[len("module."):] if k.startswith("module.") else k): v for k, v in state_dict.items()}


def matching_kinds(state_dict: Mapping[str, Any]) -> list[str]:
    """Every model kind ('raft_stereo', 'feature_fusion', 'image_fusion') with a distinctive key in the dict."""
    keys = strip_module_prefix(state_dict)
    return [kind for kind, prefixes in SIGNATURES.items() if any(k.startswith(prefixes) for k in keys)]


def checkpoint_kind(state_dict: Mapping[str, Any]) -> str | None:
    """The one model kind a state dict holds, or None when its keys show none of them (or several)."""
    kinds = matching_kinds(state_dict)
    return kinds[0] if len(kinds) == 1 else None


def is_realtime_raft_stereo(state_dict: Mapping[str, Any]) -> bool:
    """RAFT-Stereo's realtime configuration: the context trunk also makes the features (`conv2`, no `fnet`)."""
    keys = strip_module_prefix(state_dict)
    return "conv2.0.conv1.weight" in keys and "fnet.conv1.weight" not in keys


def describe_checkpoint(state_dict: Mapping[str, Any]) -> str:
    """Which of the project's models a state dict's keys look like, in words, with the loader that takes it."""
    kinds = matching_kinds(state_dict)
    if len(kinds) > 1:
        return "a mix of " + " and ".join(NAMES[k] for k in kinds) + " (no one model takes it)"
    if not kinds:
        return f"none of this project's models ({len(strip_module_prefix(state_dict))} tensors)"
    if kinds[0] == "raft_stereo" and is_realtime_raft_stereo(state_dict):
        return "RAFT-Stereo, realtime configuration (load_stereo_model with RAFTStereoConfig.realtime())"
    return f"{NAMES[kinds[0]]} ({LOADERS[kinds[0]]})"
