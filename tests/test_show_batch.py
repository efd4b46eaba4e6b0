"""`train.py --check --show-batch`: the first training batch drawn into a new PNG whose path is printed."""

import cv2
import numpy as np
import pytest
from conftest import REPO_ROOT

from rgbnir_jax.training.batch_picture import batch_columns
from rgbnir_jax.training.config import base_config
from train_helpers import train_command

SMALL = ["--config.data.train.num_scenes=4", "--config.data.train.height=32", "--config.data.train.width=48",
         "--config.data.crop=(32, 48)", "--config.data.train.style=world", "--config.data.color_augment=True"]


@pytest.fixture(scope="module")
def train():
    return train_command()


def _run(train, workdir, *flags) -> int:
    return train.main(["train.py", f"--config={REPO_ROOT / 'configs' / 'tiny.py'}", "--workdir", str(workdir),
                       *flags, *SMALL])


def test_show_batch_writes_a_new_png_and_prints_its_path(train, tmp_path, capsys):
    assert _run(train, tmp_path / "run", "--check", "--show-batch") == 0
    out = capsys.readouterr().out
    line = next(line for line in out.splitlines() if line.startswith("batch picture: "))
    path = tmp_path / "run" / "batch.png"
    assert line == f"batch picture: {path}" and "world-like" in out
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    picture = cv2.imread(str(path))
    assert picture.shape[0] > 200 and picture.shape[1] > 300 and picture.std() > 20  # four rows, three panels
    # a second one is a new file beside it: nothing the user has is replaced
    assert _run(train, tmp_path / "run", "--check", "--show-batch") == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"batch picture: {tmp_path / 'run' / 'batch-2.png'}"
    assert path.read_bytes() == data
    assert np.array_equal(cv2.imread(str(tmp_path / "run" / "batch-2.png")), picture)  # the same first batch


def test_show_batch_without_check_is_one_line(train, tmp_path, capsys):
    assert _run(train, tmp_path / "run", "--show-batch") == 2
    err = capsys.readouterr().err.strip()
    assert "--show-batch goes with --check" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_the_picture_shows_the_images_each_task_reads():
    batch = {k: None for k in ("rgb_left", "rgb_right", "nir_left", "nir_right", "rgb_left_clean")}
    raft = base_config("raft_stereo")
    assert batch_columns(raft, batch) == ["rgb_left", "rgb_right"]
    raft.raft_stereo.modality = "nir"
    assert batch_columns(raft, batch) == ["nir_left", "nir_right"]
    assert batch_columns(base_config("feature_fusion"), batch) == ["rgb_left", "rgb_right", "nir_left", "nir_right"]
    assert batch_columns(base_config("image_fusion"), batch)[-1] == "rgb_left_clean"
