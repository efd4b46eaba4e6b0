"""The paper's Table 1 beside the project's numbers: only on the released real data (issue 26 item 10).

A tiny released-layout sequence (real: no `disparity/gt`; the release's LiDAR transform: no
`calibration/lidar_to_left`) gets the column with the paper's values; the procedural sequence, rendered frames
and this project's captures do not, and the report says why.
"""

import json

import numpy as np
import pytest

from rgbnir_jax.data import layout, lidar, open_dataset
from rgbnir_jax.evaluation import cli, report
from rgbnir_jax.evaluation.cli import main
from rgbnir_jax.evaluation.sequence import ProceduralSequence

H, W, FX, BASELINE_M = 48, 64, 60.0, 0.133
FLAGS = ["--no-progress", "--checkpoints", "/nonexistent", "--no-demo", "--no-figures", "--methods", "sgbm-rgb"]


def _sequence(root, *, capture: bool = False, synthetic: bool = False, capture_attrs: bool = False,
              frames: int = 2):
    """A released-layout sequence of `frames` textured frames with LiDAR points at 2-20 m in front of the left
    camera, given in the LiDAR frame through the release's transform (or the file's own, `capture`)."""
    rng = np.random.default_rng(0)
    K = np.array([[FX, 0, W / 2], [0, FX, H / 2], [0, 0, 1]])
    calib = layout.calibration_from_K(K, BASELINE_M, (H, W))
    to_camera = lidar.DEFAULT_LIDAR_TO_LEFT_MM
    if capture:
        to_camera = np.eye(4)
        calib["lidar_to_left"] = to_camera
    seq = root / "seq"
    with layout.open_sequence_h5(seq) as h5:
        layout.write_calibration(h5, calib)
        for i in range(frames):
            rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
            nir = rng.integers(0, 255, (H, W, 1), dtype=np.uint8)
            images = {"rgb_left": rgb, "rgb_right": np.roll(rgb, -4, axis=1), "nir_left": nir,
                      "nir_right": np.roll(nir, -4, axis=1)}
            u, v = rng.uniform(8, W - 8, 30), rng.uniform(8, H - 8, 30)
            z = rng.uniform(2.0, 20.0, 30) * 1000.0  # mm
            cam = np.stack([(u - W / 2) * z / FX, (v - H / 2) * z / FX, z, np.ones_like(z)])
            points_m = (np.linalg.inv(to_camera) @ cam)[:3].T / 1000.0
            layout.write_frame(seq, h5, f"frame{i:03d}", images, lidar_points_m=points_m,
                               disparity_gt=np.full((H, W), 4.0, np.float32) if synthetic else None,
                               attrs={"condition": "day" if i % 2 == 0 else "night",
                                      **({"clock_correction_ns": np.int64(0)} if capture_attrs else {})})
    return seq


def test_released_real_data_gets_the_papers_table_1(tmp_path, capsys):
    seq = _sequence(tmp_path / "data")
    out = tmp_path / "eval"
    assert main(FLAGS + ["--data", str(seq), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert report.PAPER_COLUMN in printed
    counts = json.loads((out / "counts.json").read_text())
    assert counts["paper_column"] is True and "released real data" in counts["paper_column_why"]
    md = (out / "results.md").read_text()
    rmse = md.split("## Depth RMSE")[1].split("\n## ")[0]
    assert report.PAPER_COLUMN in rmse.splitlines()[2]
    rows = {line.split(" | ")[0].lstrip("| "): line.split(" | ") for line in rmse.splitlines()[4:] if line}
    paper = {label: cells[-2] for label, cells in rows.items()}  # the column before the source
    assert paper["SGBM / RGB"] == "-"  # the paper has no SGBM row
    expected = {"RAFT-Stereo / RGB": "8.943", "RAFT-Stereo / NIR": "9.646", "RAFT-Stereo / HSV fusion": "7.692",
                "RAFT-Stereo / YCbCr fusion": "8.528", "RAFT-Stereo / Awad et al. adaptive fusion": "7.830",
                "RAFT-Stereo / Bayesian fusion": "9.516", "RAFT-Stereo / learned image fusion": "7.567",
                "DPS-Net (Tian et al. 2023)": "7.633", "feature fusion (RGB-NIR stereo)": "6.747"}
    assert {k: paper.get(k) for k in expected} == expected  # every row the paper gives, run here or not
    assert "no depth cap" in md and "--max-depth none" in md  # the run used the 80 m cap: said beside it
    mae = md.split("## Depth MAE")[1].split("\n## ")[0]
    assert report.PAPER_COLUMN not in mae  # the reference notes give the paper's RMSE only
    csv_text = (out / "results.csv").read_text()
    assert f"depth_rmse,RAFT-Stereo / YCbCr fusion,-,-,-,8.528," in csv_text
    first = cli._FirstFrames(open_dataset(seq), 1)  # eval.py --max-frames: the wrapper is looked through
    assert report.paper_comparison(first)[0] is True


@pytest.mark.parametrize("kind, why", [("capture", "calibration/lidar_to_left"), ("synthetic", "disparity/gt"),
                                       ("capture_attrs", "clock_correction_ns")])
def test_captures_and_rendered_frames_get_no_paper_column(tmp_path, kind, why):
    seq = _sequence(tmp_path / "data", capture=kind == "capture", synthetic=kind == "synthetic",
                    capture_attrs=kind == "capture_attrs")
    out = tmp_path / "eval"
    assert main(FLAGS + ["--data", str(seq), "--out", str(out)]) == 0
    md = (out / "results.md").read_text()
    assert report.PAPER_COLUMN not in md.split("\n## ", 1)[1] and why in md
    assert json.loads((out / "counts.json").read_text())["paper_column"] is False


def test_procedural_and_library_tables_have_no_paper_column():
    shown, why = report.paper_comparison(ProceduralSequence(1, (32, 32), 0))
    assert not shown and "ProceduralSequence" in why
    results = {"all": {"raft-rgb": {"depth_rmse": 9.0}}}
    header, rows = report.table_rows(results, "depth_rmse")
    assert report.PAPER_COLUMN not in header and len(rows) == 1
    header, rows = report.table_rows(results, "depth_rmse", paper=True)
    assert header[-2] == report.PAPER_COLUMN and len(rows) == len(report.PAPER_TABLE_1)
    assert rows[0][:3] == ["RAFT-Stereo / RGB", "9.000", "8.943"]
    header, _ = report.table_rows(results, "depth_mae", paper=True)  # no MAE recorded from the paper
    assert report.PAPER_COLUMN not in header
