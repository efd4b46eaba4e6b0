"""One COLMAP structure-from-motion run through `pycolmap` (the `sfm` extra): SIFT, exhaustive matching, the
incremental mapper, on the CPU.  The images share one PINHOLE camera with the given intrinsics, held fixed in
bundle adjustment; everything else is COLMAP's default, and the mapper's seed is fixed, so a run repeats.
"""

from __future__ import annotations

import pathlib
import shutil

import numpy as np

from rgbnir_jax.data import write_png

from rgbnir_jax.experiments.sfm.metrics import SparseModel, from_pycolmap

__all__ = ["MISSING_PYCOLMAP", "import_pycolmap", "reconstruct"]

MISSING_PYCOLMAP = "pycolmap is not installed: install the sfm extra, pip install -e '.[sfm]'"


def import_pycolmap():
    """The `pycolmap` module, or SystemExit with one line naming the extra."""
    try:
        import pycolmap
    except ImportError:
        raise SystemExit(MISSING_PYCOLMAP) from None
    return pycolmap


def reconstruct(images: dict, K: np.ndarray, workdir, *, threads: int = 2, seed: int = 0) -> SparseModel:
    """The `SparseModel` of the largest reconstruction (most registered images; empty when there is none) of
    `images` (file name such as `000.png` -> (H, W, 3) or (H, W, 1) uint8, one size) with the (3, 3) pinhole
    intrinsics `K` (px), in `workdir` (emptied first: `images/`, `database.db`, `sparse/`), with `threads` CPU
    threads and the mapper's random `seed`."""
    pycolmap = import_pycolmap()
    if not images:
        raise ValueError("images must hold at least one image")
    K = np.asarray(K, np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must be (3, 3), got {K.shape}")
    workdir = pathlib.Path(workdir)
    if workdir.exists():
        shutil.rmtree(workdir)
    image_dir, sparse_dir, database = workdir / "images", workdir / "sparse", workdir / "database.db"
    for name, image in images.items():
        write_png(image_dir / name, np.asarray(image, np.uint8))
    sparse_dir.mkdir(parents=True)
    pycolmap.logging.minloglevel = 2  # errors only: COLMAP's progress lines would drown the bars

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = ",".join(f"{v:.6f}" for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads, extraction.use_gpu = int(threads), False
    pycolmap.extract_features(database, image_dir, image_names=sorted(images),
                              camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                              extraction_options=extraction, device=pycolmap.Device.cpu)
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads, matching.use_gpu = int(threads), False
    pycolmap.match_exhaustive(database, matching_options=matching, device=pycolmap.Device.cpu)

    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads, options.random_seed = int(threads), int(seed)
    options.ba_refine_focal_length = False
    options.ba_refine_principal_point = False
    options.ba_refine_extra_params = False
    models = pycolmap.incremental_mapping(database, image_dir, sparse_dir, options=options)
    if not models:
        return SparseModel.empty()
    best = max(models.values(), key=lambda r: (r.num_reg_images(), r.num_points3D()))
    return from_pycolmap(best)
