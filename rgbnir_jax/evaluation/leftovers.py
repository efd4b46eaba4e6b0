"""What a failed `eval.py` leaves in its `--out`: nothing, when it wrote no record there.

A run that fails before its first record takes out what it put into `--out` itself (`OWN_NAMES`: the lock file,
`run.json`, an empty `frames.jsonl`, the figure data), then the folders it created, each only while empty.
Nothing that was there before is touched, and a run that wrote records keeps them all (the rerun resumes).
"""

from __future__ import annotations

import os
import pathlib
import shutil

from rgbnir_jax.files.folder_lock import LOCK_NAME

from .records import FRAMES_FILE
from .resume import FIGDATA, RUN_FILE

OWN_NAMES = (LOCK_NAME, RUN_FILE, FRAMES_FILE, FRAMES_FILE + ".tmp", FIGDATA)


def missing_folders(path) -> list[pathlib.Path]:
    """`path` and those of its parents that do not exist yet, deepest first (what `mkdir -p` would create)."""
    missing = []
    folder = pathlib.Path(path).absolute()
    while not folder.exists() and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    return missing


def entries(path) -> set[str]:
    """The names in folder `path` now (empty when it does not exist)."""
    try:
        return set(os.listdir(path))
    except OSError:
        return set()


def remove_leftovers(out, before: set[str], created: list[pathlib.Path]) -> bool:
    """Take out of `out` what a run that wrote no record added; True when it did.  `before`: the names `out` held
    before the run (`entries`); `created`: the folders it created (`missing_folders` before it)."""
    out = pathlib.Path(out)
    records = out / FRAMES_FILE
    if not out.is_dir() or (records.is_file() and records.stat().st_size):
        return False
    for name in OWN_NAMES:
        path = out / name
        if name in before or not (path.exists() or path.is_symlink()):
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    for folder in created:  # deepest first: each one's parent is empty once it is gone
        try:
            folder.rmdir()
        except OSError:  # not empty: something other than this run is in it
            break
    return True
