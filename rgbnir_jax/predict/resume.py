"""Why a rerun of `rgbnir-stereo` into the same `--out` resumes, and one with other settings is refused.

Two files in `--out`, beside the outputs: `rgbnir-stereo.json`, the settings that change the results
(`run_settings`, as `eval.py` records them in its `run.json`), written before the first pair, against which a
later run is checked (refused in one line naming the differing flags); and `rgbnir-stereo.jsonl`, per pair a
`started` record before its files are written and a `done` record after them (its inputs' fingerprint and each
output's size), in `eval.py`'s records format (`evaluation.records`).  A pair is complete when its last record is
`done` from inputs with the fingerprint they have now and its outputs are all there at their recorded sizes; a
rerun skips it.  A file with an output's name that no run recorded here wrote is never replaced.
"""

from __future__ import annotations

import json
import pathlib

from rgbnir_jax.evaluation.methods import METHODS as EVAL_METHODS
from rgbnir_jax.evaluation.methods import MethodRunner
from rgbnir_jax.evaluation.records import RecordsError, append_record, read_records
from rgbnir_jax.evaluation.resume import setting_differences as _differences
from rgbnir_jax.files.atomic import write_atomically
from rgbnir_jax.predict.outputs import output_paths

SETTINGS_FILE = "rgbnir-stereo.json"
RECORDS_FILE = "rgbnir-stereo.jsonl"
EVAL_NAMES = {"raft": "raft-rgb", "feature-fusion": "feature-fusion", "image-fusion": "raft-learned",
              "sgbm": "sgbm-rgb"}  # --method -> the eval.py method that computes the same disparity
_MODEL_FLAGS = (("raft", "--model"), ("feature_fusion", "--model"), ("image_fusion", "--fusion-model"))


def run_settings(method: str, models: dict, iters: int | None) -> dict:
    """The settings of a run that change its disparities, keyed by the flag that sets them: `--method`,
    `--iters` (resolved to the model's default), `--dtype`, and per model flag its weights' identity.

    `models`: the loaded models as `MethodRunner` takes them ({"raft": ..., "image_fusion": ...,
    "feature_fusion": ...}); the identities are `MethodRunner.parameters`'."""
    parameters = MethodRunner(models, raft_iters=iters, feature_fusion_iters=iters).parameters(
        EVAL_METHODS[EVAL_NAMES[method]])
    settings: dict = {"--method": method}
    if parameters.get("iters") is not None:
        settings["--iters"] = parameters["iters"]
    for name, flag in _MODEL_FLAGS:
        if name in parameters:
            identity = dict(parameters[name])
            settings["--dtype"] = identity.pop("dtype", None)
            settings[flag] = identity
    return settings


class RunRecord:
    """The records of `--out` (module doc), checked against `settings` on opening (ValueError: other settings).

    Use as a context manager around the loop: `complete(stem, inputs)` says whether a pair can be skipped,
    `claim(index, stem)` refuses files it does not own and records the start, `finish(...)` the outputs."""

    def __init__(self, out: pathlib.Path, settings: dict):
        self.out = pathlib.Path(out)
        settings_path, records_path = self.out / SETTINGS_FILE, self.out / RECORDS_FILE
        if settings_path.exists():
            try:
                recorded = json.loads(settings_path.read_text())["settings"]
            except (ValueError, KeyError, TypeError) as err:
                raise ValueError(f"{settings_path} is damaged ({err}); use another --out") from err
            diffs = _differences(recorded, settings)
            if any(d.startswith("--method:") for d in diffs):  # the rest follows from the method
                diffs = [d for d in diffs if d.startswith("--method:")]
            if diffs:
                shown = "; ".join(diffs[:2]) + (f"; and {len(diffs) - 2} more" if len(diffs) > 2 else "")
                raise ValueError(f"--out {self.out} holds the results of a run with other settings ({shown}); "
                                 "use another --out for these")
        elif records_path.exists() and records_path.stat().st_size:
            raise ValueError(f"--out {self.out} holds {RECORDS_FILE} but no {SETTINGS_FILE} saying how its results "
                             "were made; use another --out")
        try:
            records = read_records(records_path)
        except RecordsError as err:
            raise ValueError(f"{records_path} is damaged (a bad line before its last); use another --out") from err
        self.last: dict[str, dict] = {}  # stem -> its last record
        for record in records:
            self.last[record["stem"]] = record
        if not settings_path.exists():
            write_atomically(settings_path, json.dumps({"settings": settings}, indent=1))
        self._file = None
        self._path = records_path

    def __enter__(self) -> RunRecord:
        self._file = open(self._path, "a")
        return self

    def __exit__(self, *exc) -> None:
        self._file.close()

    def complete(self, stem: str, inputs: str) -> bool:
        """Whether pair `stem` was written from inputs with fingerprint `inputs`, its outputs all there whole."""
        record = self.last.get(stem)
        if record is None or record["kind"] != "done" or record.get("inputs") != inputs:
            return False
        for name, size in record["outputs"].items():
            try:
                if (self.out / name).stat().st_size != size:
                    return False
            except OSError:
                return False
        return True

    def claim(self, index: int, stem: str) -> None:
        """Record that pair `stem` is being written; ValueError (nothing written) where a file with one of its
        outputs' names exists that no run recorded here wrote."""
        if stem not in self.last:
            for path in output_paths(self.out, stem):
                if path.exists():
                    raise ValueError(f"{path} exists and no rgbnir-stereo run recorded in {self.out / RECORDS_FILE} "
                                     "wrote it; it is kept: move it away or use another --out")
        self._append({"kind": "started", "index": index, "stem": stem})

    def finish(self, index: int, stem: str, inputs: str, paths: list[pathlib.Path]) -> None:
        """Record pair `stem` complete: made from `inputs`, its files `paths` (under `--out`) at their sizes."""
        outputs = {p.relative_to(self.out).as_posix(): p.stat().st_size for p in paths}
        self._append({"kind": "done", "index": index, "stem": stem, "inputs": inputs, "outputs": outputs})

    def _append(self, record: dict) -> None:
        append_record(self._file, record)
        self.last[record["stem"]] = record
