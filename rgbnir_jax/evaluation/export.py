"""`--export-fused DIR`: the fused images of every evaluated frame, laid out for COLMAP and YOLO-style tools.

    DIR/README.md
    DIR/<fusion>/images/left/<frame_id>.png     fused left view, 8-bit RGB PNG
    DIR/<fusion>/images/right/<frame_id>.png    fused right view
    DIR/<fusion>/cameras.txt                    COLMAP text camera model: 1 = left, 2 = right (PINHOLE)
    DIR/<fusion>/data.yaml                      YOLO (ultralytics) dataset file: train/val = images/left

`<fusion>` is `channel-sum`, `hsv`, `ycbcr`, `adaptive`, `bayesian` and, when its weights are loaded,
`learned`.

COLMAP: `colmap feature_extractor --database_path DIR/hsv/db.db --image_path DIR/hsv/images
--ImageReader.single_camera_per_folder 1 --ImageReader.camera_model PINHOLE` (one camera per view folder; the
intrinsics to pass as `--ImageReader.camera_params fx,fy,cx,cy` are in `cameras.txt`), then `exhaustive_matcher`
and `mapper` as usual.  YOLO: `yolo detect val data=DIR/hsv/data.yaml` reads `images/left/*.png` and looks for
labels in `labels/left/<frame_id>.txt` (add them and the class names to `data.yaml`).
"""

from __future__ import annotations

import pathlib
import re

import numpy as np

from rgbnir_jax.data import write_png

from .methods import FUSED_INPUTS, MethodRunner

README = __doc__.split("\n\n", 1)[1]


def safe_name(frame_id: str) -> str:
    """A file-name-safe version of a frame id (path separators and odd characters become `_`)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(frame_id)).strip("._") or "frame"


def _write_once(path: pathlib.Path, text: str) -> None:
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def _cameras_txt(frame: dict) -> str:
    h, w = np.shape(frame["rgb_left"])[:2]
    cal = frame.get("calibration", {})
    lines = ["# Camera list with one line of data per camera:",
             "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[] (PINHOLE: fx, fy, cx, cy)"]
    for cam_id, key in ((1, "K_left"), (2, "K_right")):
        K = np.asarray(cal.get(key, cal.get("K_left", np.diag([cal.get("fx", w), cal.get("fx", w), 1.0]))))
        lines.append(f"{cam_id} PINHOLE {w} {h} {K[0, 0]:.6f} {K[1, 1]:.6f} {K[0, 2]:.6f} {K[1, 2]:.6f}")
    return "\n".join(lines) + "\n"


def _data_yaml(folder: pathlib.Path) -> str:
    # ultralytics' check_det_dataset refuses a 0-class dataset, so one placeholder class is named
    return (f"# YOLO dataset of the {folder.name} fused images (add labels/left/*.txt and their class names)\n"
            f"path: {folder.resolve()}\ntrain: images/left\nval: images/left\nnames:\n  0: object\n")


class FusedExporter:
    """Writes the fused views of each frame it is called on into `root` (module doc): `fusions` (default every one
    `runner` can compute), computed by `runner` with its per-frame cache."""

    def __init__(self, root, runner: MethodRunner, fusions=None):
        self.root = pathlib.Path(root)
        self.runner = runner
        if fusions is None:
            fusions = [f for f in FUSED_INPUTS if f != "learned" or "image_fusion" in runner.models]
        bad = [f for f in fusions if f not in FUSED_INPUTS]
        if bad:
            raise ValueError(f"fusions must be among {FUSED_INPUTS}, got {bad}")
        self.fusions = list(fusions)
        self.written = 0
        _write_once(self.root / "README.md", "# Fused RGB-NIR images\n\n" + README)

    def __call__(self, frame: dict, cache: dict) -> None:
        name = safe_name(frame["frame_id"]) + ".png"
        for fusion in self.fusions:
            folder = self.root / fusion
            left_path, right_path = folder / "images" / "left" / name, folder / "images" / "right" / name
            if left_path.exists() and right_path.exists():
                continue
            left, right = self.runner.input_pair(frame, fusion, cache)
            write_png(left_path, np.clip(np.rint(left), 0, 255).astype(np.uint8))
            write_png(right_path, np.clip(np.rint(right), 0, 255).astype(np.uint8))
            _write_once(folder / "cameras.txt", _cameras_txt(frame))
            _write_once(folder / "data.yaml", _data_yaml(folder))
            self.written += 2  # the left and the right image
