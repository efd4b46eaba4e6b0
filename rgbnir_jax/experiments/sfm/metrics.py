"""What the structure-from-motion experiment measures on a sparse reconstruction, on plain numpy arrays.

`SparseModel` holds what the metrics read (`from_pycolmap` fills it).  `umeyama` is the least-squares similarity
(Umeyama 1991, IEEE TPAMI 13(4)): s, R, t minimising `sum_i |dst_i - (s R src_i + t)|^2`; `position_errors`
aligns the reconstructed camera centres to the true ones with it (SfM recovers the path only up to a
similarity) and returns each camera's remaining distance, in the true path's unit.  `summarize` makes a row.

The position error is reported only with at least `MIN_ALIGNED_CAMERAS` (4) registered cameras with a true
centre and at least half the images registered: a similarity has 7 unknowns and k centres give 3k coordinates,
so the residual keeps about (3k - 7) / 3k of the centres' squared error (2 / 9 at 3 cameras: the fit all but
absorbs it), and below half the images the error describes less than half the path.  Otherwise the tables print
"n/a (k of n registered)", and every error carries its "(k of n)".
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["SparseModel", "from_pycolmap", "umeyama", "apply_similarity", "position_errors", "summarize",
           "position_error_measurable", "ROW_KEYS", "MIN_ALIGNED_CAMERAS", "MIN_REGISTERED_FRACTION"]

MIN_ALIGNED_CAMERAS = 4  # cameras with a true centre the Sim(3) fit needs before its residual means anything
MIN_REGISTERED_FRACTION = 0.5  # share of the images registered before the error stands for the path

# A table row: the input, its images, how many were registered (and their share), 3-D points, mean track length
# (images per point), mean reprojection error (px), registered cameras with a true centre and the mean
# camera-position error after the alignment over them (m; None without a true path or with too few)
ROW_KEYS = ("input", "images", "registered", "registered_fraction", "points", "mean_track_length",
            "mean_reprojection_error_px", "aligned_cameras", "position_error_m")


@dataclasses.dataclass
class SparseModel:
    """A sparse reconstruction: the R registered `image_names`, their (R, 3) camera `centres` (the model's frame),
    (P, 3) `points` and uint8 `colors`, (P,) `track_lengths` (images per point) and `errors` (mean reprojection
    error over the track, px)."""

    image_names: list
    centres: np.ndarray
    points: np.ndarray
    colors: np.ndarray
    track_lengths: np.ndarray
    errors: np.ndarray

    @classmethod
    def empty(cls) -> "SparseModel":
        return cls([], np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros(0, int),
                   np.zeros(0))


def from_pycolmap(reconstruction) -> SparseModel:
    """The `SparseModel` of a `pycolmap.Reconstruction` (registered images only)."""
    names, centres = [], []
    for image_id in sorted(reconstruction.reg_image_ids()):
        image = reconstruction.image(image_id)
        names.append(image.name)
        centres.append(np.asarray(image.projection_center(), np.float64))
    pts = list(reconstruction.points3D.values())
    return SparseModel(
        image_names=names, centres=np.reshape(np.asarray(centres, np.float64), (-1, 3)),
        points=np.reshape(np.asarray([p.xyz for p in pts], np.float64), (-1, 3)),
        colors=np.reshape(np.asarray([p.color for p in pts], np.uint8), (-1, 3)),
        track_lengths=np.asarray([p.track.length() for p in pts], int),
        errors=np.asarray([p.error for p in pts], np.float64))


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity `(s, R, t)` with `dst ~ s R src + t`, least squares; src, dst (N, 3), N >= 3 points not all
    on one line.  R is a proper rotation (det +1)."""
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(f"src and dst must both be (N, 3), got {src.shape} and {dst.shape}")
    if src.shape[0] < 3:
        raise ValueError(f"src needs at least 3 points for a similarity, got {src.shape[0]}")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / src.shape[0]
    u, sigma, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    rotation = u @ sign @ vt
    var_s = np.mean(np.sum(xs * xs, axis=1))
    scale = float(np.trace(np.diag(sigma) @ sign) / var_s) if var_s > 0 else 1.0
    return scale, rotation, mu_d - scale * rotation @ mu_s


def apply_similarity(similarity: tuple, points: np.ndarray) -> np.ndarray:
    """`s R p + t` for each row p of `points` (N, 3)."""
    scale, rotation, translation = similarity
    return scale * np.asarray(points, np.float64) @ rotation.T + translation


def position_errors(estimated: np.ndarray, true: np.ndarray) -> np.ndarray:
    """(N,) distances between the true centres (N, 3) and the estimated ones (N, 3) after the Sim(3)
    alignment of the estimated to the true (the true path's unit)."""
    aligned = apply_similarity(umeyama(estimated, true), estimated)
    return np.linalg.norm(aligned - np.asarray(true, np.float64), axis=1)


def position_error_measurable(aligned: int, registered: int, n_images: int) -> bool:
    """Whether `aligned` cameras with a true centre, of `registered` out of `n_images`, give a position error
    worth reporting (the module doc says why)."""
    return aligned >= MIN_ALIGNED_CAMERAS and n_images > 0 and registered / n_images >= MIN_REGISTERED_FRACTION


def summarize(name: str, model: SparseModel, n_images: int, true_centres: dict | None = None) -> dict:
    """One table row (`ROW_KEYS`) for input `name` whose `n_images` images gave `model`; `true_centres` (image name
    -> (3,) true centre, or None) gives the mean position error when `position_error_measurable`."""
    n_points, registered = int(model.points.shape[0]), len(model.image_names)
    row = {"input": name, "images": int(n_images), "registered": registered,
           "registered_fraction": registered / n_images if n_images else None, "points": n_points,
           "mean_track_length": float(np.mean(model.track_lengths)) if n_points else None,
           "mean_reprojection_error_px": float(np.mean(model.errors)) if n_points else None,
           "aligned_cameras": None, "position_error_m": None}
    if true_centres:
        keep = [i for i, image in enumerate(model.image_names) if image in true_centres]
        row["aligned_cameras"] = len(keep)
        if position_error_measurable(len(keep), registered, n_images):
            truth = np.stack([np.asarray(true_centres[model.image_names[i]], np.float64) for i in keep])
            row["position_error_m"] = float(np.mean(position_errors(model.centres[keep], truth)))
    return row
