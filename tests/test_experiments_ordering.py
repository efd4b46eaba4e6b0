"""The ordering experiment: its claims on hand-made results, its refusal of other settings, and
its configs, which must train the models the evaluation's default sequence is scored with."""

import json

import pytest

from configs.ordering_recipe import ARCHITECTURE, SIZE
from rgbnir_jax.evaluation.sequence import DEFAULT_SIZE
from rgbnir_jax.experiments.ordering import experiment as ordering
from rgbnir_jax.experiments.ordering.report import claims, real_pairs_claim, write_table
from rgbnir_jax.training.config import validate


def _results(epe: dict, failures: dict | None = None) -> dict:
    """aggregate()'s layout from {condition: {method: epe}}: the paper rule's depth RMSE 5 x the EPE (m), and
    `failures` {method: count} over all (default: 3 each)."""
    rule = lambda v: {"depth_rmse": 5 * v}
    table = {c: {m: {"disp_mae": v, "disp_bad1": v / 10, "disp_bad3": v / 20, "paper_rule": rule(v)}
                 for m, v in row.items()} for c, row in epe.items()}
    methods = next(iter(epe.values()))
    table["all"] = {m: {"disp_mae": sum(epe[c][m] for c in epe) / len(epe)} for m in methods}
    for m, row in table["all"].items():
        row["paper_rule"] = dict(rule(row["disp_mae"]), depth_failures=(failures or {}).get(m, 3))
    return table


GOOD = {"raft-rgb": 1.0, "raft-learned": 0.8, "feature-fusion": 0.6, "sgbm-rgb": 5.0, "sgbm-nir": 1.5,
        "sgbm-channel-sum": 1.4, "sgbm-learned": 1.2}


def test_claims_hold_when_learned_beat_sgbm_and_the_dark_order_is_the_papers():
    checked = claims(_results({"day": dict(GOOD), "night": dict(GOOD), "dark-indoor": dict(GOOD)}))["claims"]
    assert len(checked) == 2 * (3 * 3 + 2) + 1 and all(c["holds"] for c in checked)
    assert {c["metric"] for c in checked} == {"EPE", "depth RMSE", "failures"}


def test_claims_name_each_failure():
    night = dict(GOOD, **{"feature-fusion": 1.3})  # worse than SGBM on the learned fusion (1.2) and the rest
    checked = claims(_results({"day": dict(GOOD), "night": night}))["claims"]
    failed = {(c["claim"], c["condition"], c["metric"]) for c in checked if not c["holds"]}
    assert failed == {(claim, "night", metric) for metric in ("EPE", "depth RMSE")
                      for claim in ("feature-fusion beats sgbm-nir / sgbm-channel-sum / sgbm-learned",
                                    "feature-fusion < raft-learned < raft-rgb")}
    missing = claims(_results({"night": {k: v for k, v in GOOD.items() if k != "raft-learned"}}))["claims"]
    assert not [c for c in missing if c["claim"].startswith("feature-fusion <")][0]["holds"]
    more = claims(_results({"night": dict(GOOD)}, failures={"feature-fusion": 118, "raft-rgb": 11}))["claims"]
    assert [(c["metric"], c["values"]) for c in more if not c["holds"]] == [
        ("failures", {"feature-fusion": 118.0, "raft-rgb": 11.0})]


def test_real_pairs_claim_allows_twice_sgbms_error():
    bench = lambda raft, sgbm: {"all": {"raft-rgb": {"bench_epe": raft}, "sgbm-rgb": {"bench_epe": sgbm}}}
    assert real_pairs_claim(bench(1.4, 0.75))["claims"][0]["holds"]
    assert not real_pairs_claim(bench(1.6, 0.75))["claims"][0]["holds"]
    assert not real_pairs_claim({"all": {"sgbm-rgb": {"bench_epe": 0.75}}})["claims"][0]["holds"]


def test_table_lists_every_method_and_claim(tmp_path):
    results = _results({"day": dict(GOOD), "night": dict(GOOD)})
    checked = claims(results)
    configs = ordering.model_configs(tmp_path, quick=True, progress=False)
    text = write_table(tmp_path, results, checked, configs)
    assert text.count("| yes |") == len(checked["claims"])
    assert "| SGBM on NIR | 1.50 | 1.50 | 1.50 |" in text
    assert json.loads((tmp_path / "table.json").read_text())["claims"] == checked["claims"]


def test_a_rerun_with_other_settings_is_refused(tmp_path):
    ordering.prepare_out(tmp_path, {"eval": {"seed": 0}}, fresh=False)
    ordering.prepare_out(tmp_path, {"eval": {"seed": 0}}, fresh=False)  # the same: fine
    with pytest.raises(ValueError, match="other settings.*seed"):
        ordering.prepare_out(tmp_path, {"eval": {"seed": 1}}, fresh=False)
    ordering.prepare_out(tmp_path, {"eval": {"seed": 1}}, fresh=True)


def test_retrain_redoes_the_changed_model_and_those_trained_from_it(tmp_path):
    state = {"models": {m: {"num_steps": 10} for m in ordering.MODELS}, "eval": {"seed": 0}}
    ordering.prepare_out(tmp_path, state, fresh=False)
    (tmp_path / "weights").mkdir()
    for name in (*ordering.MODELS, "eval"):
        (tmp_path / name).mkdir()
        (tmp_path / "weights" / f"{name}.npz").write_bytes(b"w")
    changed = {**state, "models": {**state["models"], "feature_fusion": {"num_steps": 20}}}
    with pytest.raises(ValueError, match="num_steps: 10 -> 20.*--retrain feature_fusion to train it again"):
        ordering.prepare_out(tmp_path, changed, fresh=False)
    assert (tmp_path / "feature_fusion").is_dir()  # a refusal removes nothing
    assert ordering.prepare_out(tmp_path, changed, fresh=False, retrain=["feature_fusion"]) == ["feature_fusion"]
    left = {p.name for p in tmp_path.iterdir()}
    assert {"raft_stereo", "image_fusion"} <= left and not {"feature_fusion", "eval"} & left
    assert not (tmp_path / "weights" / "feature_fusion.npz").exists()
    assert (tmp_path / "weights" / "raft_stereo.npz").exists()
    assert json.loads((tmp_path / "ordering.json").read_text()) == changed
    (tmp_path / "feature_fusion").mkdir()  # the retraining, interrupted: the same command resumes it
    assert ordering.prepare_out(tmp_path, changed, fresh=False, retrain=["feature_fusion"]) == []
    assert (tmp_path / "feature_fusion").is_dir()
    # a retrained RAFT-Stereo takes the two models built on it along; other changes still need naming
    assert ordering.with_dependents(["raft_stereo"]) == list(ordering.MODELS)
    raft = {**changed, "models": {**changed["models"], "raft_stereo": {"num_steps": 11}}}
    assert ordering.prepare_out(tmp_path, raft, fresh=False, retrain=["raft_stereo"]) == list(ordering.MODELS)
    other = {**raft, "models": {**raft["models"], "image_fusion": {"num_steps": 5}}}
    with pytest.raises(ValueError, match="image_fusion.num_steps"):
        ordering.prepare_out(tmp_path, other, fresh=False, retrain=["feature_fusion"])
    with pytest.raises(ValueError, match="unknown model 'hsvnet'"):
        ordering.with_dependents(["hsvnet"])


def test_a_quick_run_is_never_published(tmp_path):
    with pytest.raises(ValueError, match="--publish"):
        ordering.run(tmp_path, quick=True, publish=True, progress=False)
    assert not list(tmp_path.iterdir())  # refused before anything was written


def test_eval_settings_are_the_default_sequence():
    assert ordering.eval_settings() == {"frames_per_condition": 4, "size": None, "seed": 0,
                                        "methods": list(ordering.METHODS)}


def test_configs_train_at_the_evaluation_scale(tmp_path):
    assert SIZE == DEFAULT_SIZE
    configs = ordering.model_configs(tmp_path)
    for name, c in configs.items():
        validate(c, check_paths=False)
        assert (c.data.train.height, c.data.train.width) == SIZE and c.data.train.geometry == "rig"
        assert {k: c.model[k] for k in ("hidden_dims", "n_downsample", "n_gru_layers")} == \
            {k: ARCHITECTURE[k] for k in ("hidden_dims", "n_downsample", "n_gru_layers")}
    raft = str(tmp_path / "weights" / "raft_stereo.npz")
    assert configs["image_fusion"].image_fusion.stereo_checkpoint == raft
    assert configs["feature_fusion"].init_checkpoint == raft


@pytest.mark.slow  # three trainings and an evaluation: minutes
def test_quick_run_end_to_end(tmp_path):
    checked = ordering.run(tmp_path, quick=True, progress=False)
    assert len(checked["claims"]) == 2 * (3 * 4 + 2) + 1
    assert list(checked["sequences"]) == ["seed 1"] and checked["real"] is None
    assert (tmp_path / "eval-seed1" / "run.json").exists() and "## seed 1" in (tmp_path / "table.md").read_text()
    for name in ("table.md", "table.json", "ordering.png", "ordering.json"):
        assert (tmp_path / name).exists(), name
    assert sorted(p.name for p in (tmp_path / "weights").iterdir()) == [
        "feature_fusion.npz", "image_fusion.npz", "raft_stereo.npz"]
    again = ordering.run(tmp_path, quick=True, progress=False)  # everything reused: the same claims
    assert again == checked
