"""The inference API: the three models' loaders, their model objects and jitted pure functions."""

from rgbnir_jax.inference.loading import (DEMO_WEIGHTS, from_raft_stereo, guess_feature_fusion_config, load_feature_fusion_model,
                                          load_image_fusion_model, load_stereo_model, load_variables, variable_shapes)
from rgbnir_jax.inference.models import (CompiledModel, FeatureFusionModel, ImageFusionModel, RandomWeightsWarning,
                                         StereoModel)
from rgbnir_jax.inference.programs import make_disparity_fn, make_feature_fusion_fn, make_image_fusion_fn

__all__ = ["DEMO_WEIGHTS", "CompiledModel", "FeatureFusionModel", "ImageFusionModel", "RandomWeightsWarning", "StereoModel", "from_raft_stereo",
           "guess_feature_fusion_config", "load_feature_fusion_model", "load_image_fusion_model",
           "load_stereo_model", "load_variables", "make_disparity_fn", "make_feature_fusion_fn",
           "make_image_fusion_fn", "variable_shapes"]
