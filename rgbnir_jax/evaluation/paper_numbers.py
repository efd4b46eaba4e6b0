"""The paper's published numbers (Kim & Baek, CVPR 2025, and its supplement), whole tables, as plain data.

Every number is as the reference notes (section 6, "Published figures") transcribe the paper: the released real
test set, depth at LiDAR points in metres (MAE, RMSE), delta_k as `metrics` computes it, YOLO's detection mAP on
each input.  A `PaperTable`'s rows are keyed by `eval.py`'s method names, or for the ablation tables by the
ablation driver's variant names (the release's option names); its metrics by `metrics.py`'s names (`map` /
`map_supplement` are the paper's only).
"""

from __future__ import annotations

import dataclasses

PAPER = "Kim & Baek, CVPR 2025"
METRIC_NAMES = {"depth_mae": "MAE (m)", "depth_rmse": "RMSE (m)", "delta1": "delta1", "delta2": "delta2",
                "delta3": "delta3", "map": "mAP (Table 1)", "map_supplement": "mAP (supplement)"}
SHORT_NAMES = {"depth_mae": "MAE", "depth_rmse": "RMSE", "delta1": "d1", "delta2": "d2", "delta3": "d3",
               "map": "mAP", "map_supplement": "mAP suppl."}
SUPPLEMENT_METRICS = ("depth_mae", "depth_rmse", "delta1", "delta2", "delta3")


@dataclasses.dataclass(frozen=True)
class PaperTable:
    """One of the paper's tables: `source` (where in the paper), `condition` (of `results.json` its numbers match),
    `rows` ({row name: {metric: value}}, the paper's order), `note` (what to know beside this project's numbers)
    and `digits` (the decimals the paper prints, used for ours too)."""

    key: str
    title: str
    source: str
    condition: str
    metrics: tuple[str, ...]
    rows: dict[str, dict[str, float]]
    note: str = ""
    digits: int = 3


def _rows(names, metrics, values) -> dict[str, dict[str, float]]:
    return {name: dict(zip(metrics, row)) for name, row in zip(names, values)}


TABLE_1 = PaperTable(
    "table1", "Table 1: RAFT-Stereo with fixed weights on each input, all conditions",
    f"{PAPER}, main paper, Table 1 ((a) depth RMSE, (b) YOLO detection mAP); the supplement's detection table",
    "all", ("depth_rmse", "map", "map_supplement"),
    {"raft-rgb": {"depth_rmse": 8.943, "map": 0.756}, "raft-nir": {"depth_rmse": 9.646, "map": 0.703},
     "raft-ycbcr": {"depth_rmse": 8.528, "map": 0.571, "map_supplement": 0.745},
     "raft-bayesian": {"depth_rmse": 9.516, "map": 0.745, "map_supplement": 0.773},
     "raft-darkvision": {"depth_rmse": 8.313, "map": 0.762, "map_supplement": 0.571},
     "raft-adaptive": {"depth_rmse": 7.830, "map": 0.773, "map_supplement": 0.762},
     "raft-vgg": {"depth_rmse": 9.654, "map": 0.726}, "raft-hsv": {"depth_rmse": 7.692, "map": 0.744},
     "raft-learned": {"depth_rmse": 7.567, "map": 0.809, "map_supplement": 0.828}},
    "mAP is the paper's only: eval.py measures no detection (README, Detection on fused images). The "
    "supplement's detection table gives other mAP values for five rows (the two disagree); '-' where the notes "
    "record no other value.")

FEATURE_TABLE = PaperTable(
    "feature", "Feature-based depth, all conditions", f"{PAPER}, main paper, feature-based depth table",
    "all", ("depth_rmse",),
    {"raft-rgb": {"depth_rmse": 8.943}, "raft-nir": {"depth_rmse": 9.646}, "cs-stereo": {"depth_rmse": 8.941},
     "cspd": {"depth_rmse": 10.101}, "dpsnet": {"depth_rmse": 7.633}, "raft-learned": {"depth_rmse": 7.567},
     "feature-fusion": {"depth_rmse": 6.747}},
    "CS-Stereo, CSPD and DPSNet were fine-tuned on the paper's synthetic and real data; eval.py lists them and "
    "skips them (no weights).")

_SUPPLEMENT_ROWS = ("raft-rgb", "raft-nir", "raft-ycbcr", "raft-bayesian", "raft-darkvision", "raft-adaptive",
                    "raft-vgg", "raft-hsv", "cs-stereo", "cspd", "dpsnet", "raft-learned", "feature-fusion")
_CONDITION_NOTE = ("the supplement's {c} frames are compared with this run's '{c}' condition; how the paper's "
                   "indoor frames fall into its day and night split is not in the notes, and Table 1's "
                   "all-conditions RMSE lies above both its day and night values (RGB 8.943 against 4.788 and "
                   "8.486), so its 'all' holds more than the day and night frames.")


def _supplement(condition: str, values) -> PaperTable:
    return PaperTable(condition, f"Supplement: per condition, {condition}",
                      f"{PAPER}, supplement, per-condition table ({condition})", condition, SUPPLEMENT_METRICS,
                      _rows(_SUPPLEMENT_ROWS, SUPPLEMENT_METRICS, values), _CONDITION_NOTE.format(c=condition), 4)


SUPPLEMENT_DAY = _supplement("day", (
        (2.6322, 4.7878, 0.7392, 0.8647, 0.9353), (2.7229, 5.017, 0.7245, 0.8432, 0.9284),
        (2.6491, 5.0697, 0.7283, 0.8398, 0.9323), (2.6449, 4.8911, 0.7367, 0.8647, 0.9377),
        (2.8401, 5.1645, 0.7264, 0.8562, 0.9277), (2.6662, 4.8777, 0.7408, 0.8652, 0.9289),
        (2.6348, 4.7804, 0.7394, 0.8648, 0.9352), (2.6384, 4.8087, 0.7361, 0.8655, 0.937),
        (4.8067, 6.5301, 0.1842, 0.4313, 0.6679), (4.9555, 9.3971, 0.7782, 0.8251, 0.8547),
        (2.5224, 4.6475, 0.7584, 0.8692, 0.9434), (2.5498, 4.6787, 0.771, 0.8586, 0.9240),
        (2.4938, 4.3216, 0.7765, 0.8665, 0.9414)))
SUPPLEMENT_NIGHT = _supplement("night", (
        (3.7596, 8.4858, 0.5368, 0.8548, 0.9604), (3.3059, 7.6952, 0.5978, 0.8832, 0.9673),
        (3.0223, 6.1631, 0.5127, 0.8875, 0.9745), (3.3822, 7.2234, 0.5409, 0.8747, 0.9672),
        (3.7542, 8.3078, 0.5408, 0.8548, 0.957), (3.3019, 7.5157, 0.5576, 0.7805, 0.8483),
        (3.2415, 6.809, 0.5422, 0.8823, 0.9685), (3.6597, 7.2938, 0.4821, 0.7238, 0.8175),
        (5.7455, 7.6971, 0.1491, 0.3468, 0.553), (4.0065, 10.4303, 0.5426, 0.7777, 0.8628),
        (3.8131, 9.157, 0.5362, 0.858, 0.9606), (3.2169, 7.1046, 0.5474, 0.8927, 0.9779),
        (2.9038, 5.5321, 0.5665, 0.8905, 0.9768)))

EVAL_TABLES = (TABLE_1, FEATURE_TABLE, SUPPLEMENT_DAY, SUPPLEMENT_NIGHT)

_ONE_MODEL = ("the ETH3D start, the bAFF fusion and the fused-NIR volumes are one model (the main table's "
              "feature fusion); its delta1 reads 0.6526 in the encoder table and 0.6422 in the other two.")
ABLATION_ENCODER = PaperTable(
    "encoder", "Supplement ablation: the pretrained encoder", f"{PAPER}, supplement, encoder ablation", "all",
    SUPPLEMENT_METRICS, _rows(("raftstereo-sceneflow.pth", "raftstereo-middlebury.pth", "raftstereo-eth3d.pth"),
                              SUPPLEMENT_METRICS, ((2.6191, 6.7860, 0.6473, 0.8768, 0.9545),
                                                   (5.0356, 8.8270, 0.2838, 0.4143, 0.4594),
                                                   (2.5886, 6.7470, 0.6526, 0.8775, 0.9556))), _ONE_MODEL, 4)
ABLATION_FUSION = PaperTable(
    "fusions", "Supplement ablation: the fusion module", f"{PAPER}, supplement, fusion-module ablation", "all",
    SUPPLEMENT_METRICS, _rows(("add", "ConCat", "mul", "weight", "bAFF"), SUPPLEMENT_METRICS, (
        (2.611, 6.5365, 0.6526, 0.8772, 0.9552), (2.5719, 6.004, 0.6455, 0.8782, 0.954),
        (2.4524, 5.8743, 0.6634, 0.8768, 0.9517), (2.6251, 6.9073, 0.6491, 0.8686, 0.9535),
        (2.5886, 6.7470, 0.6422, 0.8775, 0.9556))),
    "the paper's rows: addition, concatenation, multiplication, weighted sum (RGB 0.25, NIR 0.75), attentional "
    "(bAFF); AFF and iAFF are the release's other options. " + _ONE_MODEL, 4)
ABLATION_VOLUMES = PaperTable(
    "schedules", "Supplement ablation: the correlation volumes", f"{PAPER}, supplement, correlation-volume "
    "ablation (main paper Table 3)", "all",
    SUPPLEMENT_METRICS, _rows(("Fusion", "Origin", "Mixed", "Nir"), SUPPLEMENT_METRICS, (
        (3.3979, 7.4405, 0.5073, 0.7409, 0.8073), (2.6508, 8.5712, 0.6575, 0.8841, 0.9555),
        (2.5238, 7.4262, 0.6336, 0.8763, 0.9550), (2.5886, 6.7470, 0.6422, 0.8775, 0.9556))),
    "the paper's rows: fused only, RGB-NIR alternating, fused-RGB-NIR, fused-NIR (the release's Fusion, "
    "Origin, Mixed, Nir). " + _ONE_MODEL, 4)

ABLATION_TABLES = {t.key: t for t in (ABLATION_VOLUMES, ABLATION_FUSION, ABLATION_ENCODER)}
