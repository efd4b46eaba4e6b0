"""The fused export (`eval.py --export-fused`, rgbnir_jax/evaluation/export.py) read as ultralytics reads a YOLO
detection dataset, without weights (issue 29 item 4).

The layout test runs always (ultralytics' documented layout: `data.yaml` with `path`, `train`, `val`, `names`;
labels found by replacing the last `images/` of an image path with `labels/` and its suffix with `.txt`); the
checker tests use ultralytics' own `check_det_dataset` and `verify_image_label` and skip when it is absent (it
is not a dependency: the `yolo` extra of pyproject.toml).
"""

from __future__ import annotations

import os
import pathlib
import tempfile

import numpy as np
import pytest
import yaml

from rgbnir_jax.data import read_png
from rgbnir_jax.evaluation.export import FusedExporter
from rgbnir_jax.evaluation.methods import MethodRunner
from rgbnir_jax.evaluation.sequence import ProceduralSequence

SIZE = (32, 48)
FUSIONS = ("channel-sum", "hsv")


@pytest.fixture(scope="module")
def export(tmp_path_factory):
    root = tmp_path_factory.mktemp("fused")
    sequence = ProceduralSequence(1, SIZE, seed=3, conditions=("day", "night"))
    exporter = FusedExporter(root, MethodRunner({}), fusions=list(FUSIONS))
    for i in range(len(sequence)):
        exporter(sequence[i], {})
    return root


@pytest.fixture(scope="module")
def ultralytics_utils():
    # no network, settings in a temporary folder (not the user's ~/.config)
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_CONFIG_DIR", tempfile.mkdtemp(prefix="ultralytics-config-"))
    try:
        from ultralytics.data import utils
    except ImportError as err:  # not installed (or a dependency of its import is missing)
        pytest.skip(f"ultralytics not importable ({err}); pip install -e .[yolo] to run this check")
    return utils


def _images(export, fusion):
    return sorted((export / fusion / "images" / "left").glob("*.png"))


def test_layout_matches_the_documented_yolo_layout(export):
    for fusion in FUSIONS:
        data = yaml.safe_load((export / fusion / "data.yaml").read_text())
        assert pathlib.Path(data["path"]) == (export / fusion).resolve()
        assert data["train"] == data["val"] == "images/left"
        assert isinstance(data["names"], dict) and data["names"], "a 0-class dataset is refused by ultralytics"
        images = _images(export, fusion)
        assert [p.name for p in images] == ["day-000.png", "night-000.png"]
        for path in images:
            image = read_png(path)
            assert image.shape == (*SIZE, 3) and image.dtype == np.uint8
            assert (export / fusion / "images" / "right" / path.name).exists()


def test_check_det_dataset_accepts_every_exported_data_yaml(export, ultralytics_utils):
    for fusion in FUSIONS:
        data = ultralytics_utils.check_det_dataset(str(export / fusion / "data.yaml"))
        assert data["nc"] == 1 and data["names"] == {0: "object"}
        assert pathlib.Path(data["train"]) == (export / fusion / "images" / "left").resolve()
        assert pathlib.Path(data["val"]).is_dir()


def _verify(utils, image: pathlib.Path, nc: int = 1):
    label = pathlib.Path(utils.img2label_paths([str(image)])[0])
    return label, utils.verify_image_label((str(image), str(label), "", False, nc, 0, 0, False))


def test_verify_image_label_reads_images_and_hand_written_labels(export, ultralytics_utils):
    images = _images(export, "hsv")
    label, result = _verify(ultralytics_utils, images[0])
    assert label == export / "hsv" / "labels" / "left" / "day-000.txt"  # where export.py says labels go
    im_file, lb, shape, _, _, nm, nf, ne, nc, _ = result
    assert (nm, nf, ne, nc) == (1, 0, 0, 0)  # no label yet: missing, not corrupt
    assert tuple(shape) == SIZE and lb.shape == (0, 5)

    label.parent.mkdir(parents=True, exist_ok=True)
    label.write_text("0 0.5 0.5 0.25 0.5\n")  # one box, class 0, centred, a quarter wide, half high
    _, (_, lb, shape, _, _, nm, nf, ne, nc, _) = _verify(ultralytics_utils, images[0])
    assert (nm, nf, ne, nc) == (0, 1, 0, 0)
    np.testing.assert_allclose(lb, [[0, 0.5, 0.5, 0.25, 0.5]])

    bad = export / "hsv" / "labels" / "left" / "night-000.txt"
    bad.write_text("3 0.5 0.5 0.25 0.5\n")  # class 3 of a 1-class dataset: corrupt
    _, result = _verify(ultralytics_utils, images[1])
    assert result[8] == 1 and "exceeds dataset class count" in result[9]
