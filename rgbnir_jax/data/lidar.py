"""LiDAR ground truth: projection into the stereo views, the occlusion filter, consistency masks, densifiers.

Conventions (reference notes section 3):

- LiDAR points are (N, 3) metres in the LiDAR frame; x1000 gives millimetres.  All-zero points are invalid
  returns and are dropped.
- `lidar_to_camera` is a 4x4 matrix taking LiDAR millimetres to left-camera millimetres.  The release stores
  the opposite direction in `meta/jai_transform_left.npy`; the default here is its inverse
  (`DEFAULT_LIDAR_TO_LEFT_MM`, the official file's values).  `load_lidar_to_camera(path)` reads and inverts
  such a file.
- Pinhole projection with `mtx_left`; disparity `d = fx * B / Z + (cx_left - cx_right)` with B = |T| (mm),
  the second term being zero for rectified cameras with a shared principal point.  The right view sees
  the point at `u - d`.
- The occlusion filter (`refine_disparity_points`: a point much deeper than a close neighbour shows through
  a foreground surface) is the release's; the paper's Algorithm 1 prints its second inequality the other way
  round.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import numpy as np

if TYPE_CHECKING:
    from scipy.spatial import cKDTree  # imported where used: scipy.spatial is large, and only the LiDAR tools need it

__all__ = [
    "DEFAULT_LIDAR_TO_LEFT_MM", "JAI_TRANSFORM_LEFT_MM", "load_lidar_to_camera", "project_lidar",
    "refine_disparity_points", "refine_disparity_points_bruteforce", "left_right_consistency",
    "sparse_disparity_map", "register_densifier", "densify", "DENSIFIERS",
]

# meta/jai_transform_left.npy of the release (left camera mm -> LiDAR mm)
JAI_TRANSFORM_LEFT_MM = np.array([
    [-9.77188517e-01, -2.01604492e-03, 2.12364164e-01, 2.07604987e02],
    [-2.12373733e-01, 9.19550513e-03, -9.77145250e-01, -1.33674812e02],
    [1.71729571e-05, -9.99955688e-01, -9.41389700e-03, -3.52690449e01],
    [0.0, 0.0, 0.0, 1.0],
])
DEFAULT_LIDAR_TO_LEFT_MM = np.linalg.inv(JAI_TRANSFORM_LEFT_MM)


def load_lidar_to_camera(path) -> np.ndarray:
    """The LiDAR-mm -> left-camera-mm matrix from a release-style `jai_transform_left.npy` (its inverse)."""
    m = np.load(path)
    if m.shape != (4, 4):
        raise ValueError(f"{path}: expected a 4x4 matrix, got shape {m.shape}")
    return np.linalg.inv(m)


def project_lidar(points_m: np.ndarray, calibration: dict, *, lidar_to_camera: np.ndarray | None = None,
                  image_size: tuple[int, int] | None = None) -> dict:
    """Project (N, 3) LiDAR points in metres (LiDAR frame) into the left view of `calibration` (`mtx_left`,
    `mtx_right` 3x3, `T` (3,) mm) through `lidar_to_camera` (4x4 LiDAR-mm -> left-camera-mm, default
    `DEFAULT_LIDAR_TO_LEFT_MM`); with `image_size` (height, width) points outside the image are dropped.

    Returns `uvd` (M, 3) float32 (u, v and disparity, pixels), `u_right` (M,) float32, `depth_mm` (M,) float32
    and `index` (M,) int64, the rows of `points_m` kept.
    """
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    m = DEFAULT_LIDAR_TO_LEFT_MM if lidar_to_camera is None else np.asarray(lidar_to_camera, np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"lidar_to_camera must be 4x4, got shape {m.shape}")
    index = np.nonzero(((pts[:, 0] != 0) | (pts[:, 1] != 0)) & np.all(np.isfinite(pts), axis=1))[0]
    cam = pts[index] * 1000.0 @ m[:3, :3].T + m[:3, 3]
    K, K_r = np.asarray(calibration["mtx_left"], np.float64), np.asarray(calibration["mtx_right"], np.float64)
    baseline = float(np.linalg.norm(np.asarray(calibration["T"], np.float64)))
    z = cam[:, 2]
    front = z > 1e-6
    cam, z, index = cam[front], z[front], index[front]
    u = K[0, 0] * cam[:, 0] / z + K[0, 2]
    v = K[1, 1] * cam[:, 1] / z + K[1, 2]
    d = K[0, 0] * baseline / z + (K[0, 2] - K_r[0, 2])
    keep = np.ones(u.shape, bool)
    if image_size is not None:
        h, w = image_size
        keep = (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    uvd = np.stack([u, v, d], axis=1)[keep].astype(np.float32)
    return {"uvd": uvd, "u_right": (u - d)[keep].astype(np.float32), "depth_mm": z[keep].astype(np.float32),
            "index": index[keep]}


def _check_points(points, alpha, beta) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be (N, 3) (u, v, disparity), got shape {pts.shape}")
    if not np.all(np.isfinite(pts)) or (pts.size and pts[:, 2].min() <= 0):
        raise ValueError("points must be finite with positive disparity")
    if not (alpha >= 0 and 0 < beta <= 1):
        raise ValueError(f"need alpha >= 0 and 0 < beta <= 1, got alpha={alpha}, beta={beta}")
    return pts


def refine_disparity_points_bruteforce(points, alpha: float = 0.75, beta: float = 0.85) -> np.ndarray:
    """The filter's definition, O(N^2) (for tests): keep mask (N,) bool."""
    pts = _check_points(points, alpha, beta)
    u, v, d = pts[:, 0], pts[:, 1], pts[:, 2]
    dist = np.sqrt((u[:, None] - u[None]) ** 2 + (v[:, None] - v[None]) ** 2)
    drop = (dist <= alpha * d[:, None]) & (d[:, None] < beta * d[None])
    return ~drop.any(axis=1)


def _square_max_table(cells_x, cells_y, d, shape, levels):
    """Sparse table of maxima over 2^k x 2^k cell squares (k < levels), padded with -inf."""
    gh, gw = shape
    base = np.full((gh, gw), -np.inf)
    np.maximum.at(base, (cells_y, cells_x), d)
    tables = [base]
    for k in range(1, levels):
        s = 1 << (k - 1)
        prev = np.pad(tables[-1], ((0, s), (0, s)), constant_values=-np.inf)
        tables.append(np.maximum(np.maximum(prev[:gh, :gw], prev[s:s + gh, :gw]),
                                 np.maximum(prev[:gh, s:s + gw], prev[s:s + gh, s:s + gw])))
    return tables


def _query_square(tables, x0, y0, side, shape):
    """Max over the cell square [x0, x0 + side) x [y0, y0 + side), clipped to the grid; -inf if empty."""
    gh, gw = shape
    side = np.maximum(side, 1)
    k = np.minimum(np.floor(np.log2(side)).astype(np.int64), len(tables) - 1)
    s = 1 << k
    x1, y1 = x0 + side - s, y0 + side - s  # the far corner squares; overlap covers the query
    out = np.full(x0.shape, -np.inf)
    for level in np.unique(k):
        sel = k == level
        t = tables[level]
        for xs in (x0[sel], x1[sel]):
            for ys in (y0[sel], y1[sel]):
                # a corner square is clipped to the grid; outside squares hold no points
                inside = (xs < gw) & (ys < gh) & (xs + s[sel] > 0) & (ys + s[sel] > 0)
                val = t[np.clip(ys, 0, gh - 1), np.clip(xs, 0, gw - 1)]
                out[sel] = np.maximum(out[sel], np.where(inside, val, -np.inf))
    return out


def _exact_occluded(pts: np.ndarray, query: np.ndarray, alpha: float, beta: float, chunk: int = 2048):
    """Exact occlusion test for the points `query`: is there j with |p_i - p_j| <= alpha d_i, d_i < beta d_j?

    The occluders of i are a prefix of the points sorted by decreasing disparity.  That prefix is split into
    whole chunks, grouped as aligned power-of-two runs of chunks (a Fenwick decomposition, each run with
    its own k-d tree, asked for the nearest point within the radius), and a partial chunk asked for all
    points in the disc and filtered by rank.
    """
    u, v, d = pts[:, 0], pts[:, 1], pts[:, 2]
    order = np.argsort(-d, kind="stable")
    xy = pts[order, :2]
    scaled = beta * d[order]  # non-increasing; j occludes i by disparity iff d_i < scaled[rank j]
    prefix = np.searchsorted(-scaled, -d[query], side="left")  # count of ranks with scaled > d_i
    r = alpha * d[query]
    full, rem = prefix // chunk, prefix % chunk
    from scipy.spatial import cKDTree

    hit = np.zeros(len(query), bool)
    trees: dict[tuple[int, int], cKDTree] = {}

    def tree(first: int, count: int) -> cKDTree:
        if (first, count) not in trees:
            trees[(first, count)] = cKDTree(xy[first * chunk:(first + count) * chunk])
        return trees[(first, count)]

    def exact(sel, cand_local, first):  # the k-d tree radius is padded; recheck with the definition's formula
        j = order[first * chunk + cand_local]
        i = query[sel]
        return np.sqrt((u[j] - u[i]) ** 2 + (v[j] - v[i]) ** 2) <= r[sel]

    for k in range(int(full.max()).bit_length() if len(full) else 0):
        has = ((full >> k) & 1).astype(bool) & ~hit
        first = (full >> (k + 1)) << (k + 1)
        for f in np.unique(first[has]):
            sel = np.nonzero(has & (first == f))[0]
            bound = float(r[sel].max()) * (1 + 1e-9) + 1e-12
            dist, idx = tree(int(f), 1 << k).query(pts[query[sel], :2], k=1, distance_upper_bound=bound)
            close = dist <= r[sel] * (1 + 1e-9) + 1e-12
            ok = np.zeros(len(sel), bool)
            ok[close] = exact(sel[close], idx[close], int(f))
            hit[sel] |= ok
    for i in np.nonzero((rem > 0) & ~hit)[0]:
        c = int(full[i])
        nb = np.asarray(tree(c, 1).query_ball_point(pts[query[i], :2], r[i] * (1 + 1e-9) + 1e-12), np.int64)
        nb = nb[nb < rem[i]]
        if len(nb):
            hit[i] = bool(np.any(exact(np.full(len(nb), i), nb, c)))
    return hit


def refine_disparity_points(points, alpha: float = 0.75, beta: float = 0.85) -> np.ndarray:
    """Occlusion filter for projected LiDAR points (N, 3) = (u, v, disparity); returns the keep mask (N,).

    Point i is dropped when a point j exists with `|p_i - p_j| <= alpha * d_i` and `d_i < beta * d_j`.
    Grid-bucketed, never N x N: a square-max sparse table over a pixel grid gives, per point, the largest
    disparity in the bounding square of its disc (keep when even that does not occlude) and in a square
    inscribed in the disc (drop when that already occludes); the few undecided points are checked exactly
    against their disc's neighbours from a k-d tree.  Equals `refine_disparity_points_bruteforce`.
    """
    pts = _check_points(points, alpha, beta)
    n = len(pts)
    if n == 0:
        return np.zeros(0, bool)
    u, v, d = pts[:, 0], pts[:, 1], pts[:, 2]
    r = alpha * d
    umin, vmin = u.min(), v.min()
    extent = max(u.max() - umin, v.max() - vmin, 1.0)
    cell = max(1.0, extent / 1024.0)  # cells of >= 1 px, at most ~1024 per side
    cx = np.floor((u - umin) / cell).astype(np.int64)
    cy = np.floor((v - vmin) / cell).astype(np.int64)
    shape = (int(cy.max()) + 1, int(cx.max()) + 1)
    levels = int(np.ceil(np.log2(max(shape) + 1))) + 1
    tables = _square_max_table(cx, cy, d, shape, levels)
    # superset: every cell touching the disc's bounding box
    ox0 = np.floor((u - r - umin) / cell).astype(np.int64)
    oy0 = np.floor((v - r - vmin) / cell).astype(np.int64)
    side_o = np.maximum(np.floor((u + r - umin) / cell).astype(np.int64) - ox0,
                        np.floor((v + r - vmin) / cell).astype(np.int64) - oy0) + 1
    outer = _query_square(tables, ox0, oy0, side_o, shape)
    maybe = d < beta * outer
    # subset: cells lying wholly inside the square inscribed in the disc (half side r / sqrt(2), shrunk
    # slightly so rounding cannot admit a point beyond r)
    a = r / np.sqrt(2.0) * (1 - 1e-9)
    ix0 = np.ceil((u - a - umin) / cell).astype(np.int64)
    iy0 = np.ceil((v - a - vmin) / cell).astype(np.int64)
    ix1 = np.floor((u + a - umin) / cell).astype(np.int64)
    iy1 = np.floor((v + a - vmin) / cell).astype(np.int64)
    ix0, iy0 = np.maximum(ix0, 0), np.maximum(iy0, 0)  # a subset must not reach before the grid
    side_i = np.minimum(ix1 - ix0, iy1 - iy0)
    inner = np.where(side_i >= 1, _query_square(tables, ix0, iy0, np.maximum(side_i, 1), shape), -np.inf)
    sure = d < beta * inner
    drop = sure.copy()
    undecided = np.nonzero(maybe & ~sure)[0]
    if len(undecided):
        drop[undecided] = _exact_occluded(pts, undecided, alpha, beta)
    return ~drop


def left_right_consistency(disp_left: np.ndarray, disp_right: np.ndarray, threshold: float = 1.0) -> np.ndarray:
    """Occlusion mask of a dense left disparity map: True where the right map agrees (H, W) bool.

    Left pixel (x, y) is consistent when `x - d_L` falls inside the image and
    `|d_L(x, y) - d_R(x - d_L, y)| <= threshold` (d_R sampled with linear interpolation along the row).
    """
    dl, dr = np.asarray(disp_left, np.float32), np.asarray(disp_right, np.float32)
    if dl.ndim != 2 or dl.shape != dr.shape:
        raise ValueError(f"disp_left and disp_right must be (H, W) of one shape, got {dl.shape}, {dr.shape}")
    h, w = dl.shape
    xr = np.arange(w, dtype=np.float32)[None] - dl
    inside = np.isfinite(xr) & (xr >= 0) & (xr <= w - 1)
    x0 = np.clip(np.floor(np.where(inside, xr, 0)), 0, w - 2 if w > 1 else 0).astype(np.int64)
    x1 = np.minimum(x0 + 1, w - 1)
    f = np.where(inside, xr, 0) - x0
    rows = np.arange(h)[:, None]
    sampled = dr[rows, x0] * (1 - f) + dr[rows, x1] * f
    return inside & (np.abs(dl - sampled) <= threshold)


def sparse_disparity_map(uvd: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H, W) float32 map, NaN where no point; a point goes to its rounded pixel, the nearest one winning."""
    out = np.full(height * width, -np.inf, np.float32)
    uvd = np.asarray(uvd, np.float32).reshape(-1, 3)
    x, y = np.round(uvd[:, 0]).astype(np.int64), np.round(uvd[:, 1]).astype(np.int64)
    ok = (x >= 0) & (x < width) & (y >= 0) & (y < height)
    np.maximum.at(out, y[ok] * width + x[ok], uvd[ok, 2])
    return np.where(np.isfinite(out), out, np.nan).reshape(height, width)


# A densifier turns sparse LiDAR disparity into a dense map: fn(sample: dict) -> (H, W) float32, NaN unknown.
# `sample` is a dataset item (images, `lidar_uvd`, `calibration`).  The paper used BPNet (external).
DENSIFIERS: dict[str, Callable[[dict], np.ndarray]] = {}


def register_densifier(name: str, fn: Callable[[dict], np.ndarray]) -> None:
    """Make `fn(sample) -> dense disparity (H, W)` available as `densify(sample, name)`."""
    DENSIFIERS[name] = fn


def _nearest(sample: dict) -> np.ndarray:
    """Baseline densifier: each pixel takes the disparity of the nearest LiDAR point (no edge awareness)."""
    h, w = sample["rgb_left"].shape[:2]
    uvd = np.asarray(sample["lidar_uvd"])
    if len(uvd) == 0:
        return np.full((h, w), np.nan, np.float32)
    from scipy.spatial import cKDTree

    yy, xx = np.mgrid[:h, :w]
    _, idx = cKDTree(uvd[:, :2]).query(np.stack([xx.ravel(), yy.ravel()], 1))
    return uvd[idx, 2].reshape(h, w).astype(np.float32)


register_densifier("nearest", _nearest)


def densify(sample: dict, densifier: str | Callable[[dict], np.ndarray] = "nearest") -> np.ndarray:
    """Dense (H, W) float32 disparity for a dataset item, by a registered name or a callable."""
    fn = DENSIFIERS.get(densifier) if isinstance(densifier, str) else densifier
    if fn is None:
        raise ValueError(f"unknown densifier {densifier!r}; registered: {sorted(DENSIFIERS)}")
    out = np.asarray(fn(sample), np.float32)
    if out.shape != sample["rgb_left"].shape[:2]:
        raise ValueError(f"densifier returned shape {out.shape}, expected {sample['rgb_left'].shape[:2]}")
    return out
