"""The paper's experiments beyond the stereo table: ablation drivers (`ablations`), dataset statistics
(`dataset_stats`) and structure from motion on fused images (`sfm`), each a `python -m` command."""
