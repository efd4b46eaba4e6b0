"""Evaluation of stereo methods on RGB-NIR frames per lighting condition (`python eval.py`, whose command line is
`rgbnir_jax/cli/evaluate.py`): `metrics` (and `benchmark_metrics`), the method registry (`methods`, `baselines`),
the built-in `sequence`, the resumable `runner` (`scoring`, `resume`, `records`, `frames`), `report`,
`paper_numbers` / `paper_tables`, `figures`, `export` (fused images for COLMAP / YOLO) and `checkpoints`.
"""

from .methods import METHODS, MethodRunner, select_methods
from .metrics import depth_metrics, disparity_metrics
from .sequence import ProceduralSequence

__all__ = ["METHODS", "MethodRunner", "select_methods", "depth_metrics", "disparity_metrics",
           "ProceduralSequence"]
