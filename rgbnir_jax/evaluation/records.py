"""`frames.jsonl`, the evaluation's per-frame records: read, appended one at a time (synced after each), and
the records of frames whose inputs changed taken out.  Every record has `kind`, `index` (the frame's position
in the dataset) and, where the dataset's files are known, `inputs` (`frames.frame_fingerprints`).
"""

from __future__ import annotations

import json
import os
import pathlib

from rgbnir_jax.files.atomic import write_atomically

FRAMES_FILE = "frames.jsonl"


class RecordsError(ValueError):
    """A records file has a bad line that is not its torn last line: damaged, not merely interrupted."""


def read_records(path) -> list[dict]:
    """Records of a `frames.jsonl`.  Only a torn last line (what a kill in the middle of a write leaves) is
    dropped, and the file truncated before it; a bad line elsewhere raises `RecordsError` naming it."""
    path = pathlib.Path(path)
    if not path.exists():
        return []
    lines = path.read_bytes().split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    records, good_bytes = [], 0
    for number, line in enumerate(lines, 1):
        try:
            record = json.loads(line)
            if not isinstance(record, dict) or "kind" not in record or "index" not in record:
                raise ValueError("not a record (no kind and index)")
        except ValueError as err:  # JSONDecodeError is a ValueError
            if number == len(lines):
                break  # the torn last line
            raise RecordsError(f"{path}: line {number} of {len(lines)} is damaged ({err}): not a torn last "
                               "line; move the file away or pass --fresh to start over") from err
        records.append(record)
        good_bytes += len(line) + 1
    if good_bytes < path.stat().st_size:
        with open(path, "r+b") as f:
            f.truncate(good_bytes)
    return records


def append_record(f, record: dict) -> None:
    """Write `record` as one line of the open records file `f`, on disk before this returns."""
    f.write(json.dumps(record) + "\n")
    f.flush()
    os.fsync(f.fileno())


def changed_frames(records: list[dict], fingerprints: list[str | None] | None) -> tuple[set[int], set[int]]:
    """(changed, unverified): frame indices whose records were made from other inputs than the frame's
    `fingerprints` now, and those with a record that carries no fingerprint (an older eval.py's) although the
    frame has one now.  Both empty without fingerprints (a dataset whose files are unknown)."""
    changed: set[int] = set()
    unverified: set[int] = set()
    if fingerprints is None:
        return changed, unverified
    for r in records:
        index = r["index"]
        now = fingerprints[index] if 0 <= index < len(fingerprints) else None
        if now is None:
            continue
        if r.get("inputs") is None:
            unverified.add(index)
        elif r["inputs"] != now:
            changed.add(index)
    return changed, unverified - changed


def drop_frames(path, records: list[dict], indices: set[int]) -> list[dict]:
    """Rewrite the records file `path` (atomically) without the records of frames `indices`; returns those kept."""
    path = pathlib.Path(path)
    kept = [r for r in records if r["index"] not in indices]
    write_atomically(path, "".join(json.dumps(r) + "\n" for r in kept), temp=path.with_name(path.name + ".tmp"))
    return kept
