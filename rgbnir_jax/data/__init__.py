"""Data: readers for SceneFlow and the released RGB-NIR dataset, LiDAR ground truth, grain pipelines.

`open_dataset(root, **options)` detects the format from the folder; see `data/README.md` for the formats.
"""

from .dataset import DEFAULT_ROOT, FORMATS, detect_format, open_dataset
from .errors import DataError, ErrorPolicy
from .images import read_png, write_png
from .pfm import read_pfm, write_pfm
from .released import ReleasedDataset
from .sceneflow import SceneFlowDataset, load_sceneflow_frame, read_camera_data

__all__ = [
    "DEFAULT_ROOT", "FORMATS", "detect_format", "open_dataset", "DataError", "ErrorPolicy", "read_png", "write_png",
    "read_pfm", "write_pfm", "ReleasedDataset", "SceneFlowDataset", "load_sceneflow_frame", "read_camera_data",
]
