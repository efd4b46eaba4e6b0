"""LiDAR ground truth: the occlusion filter against its definition, projection, consistency mask."""

from __future__ import annotations


import numpy as np
import pytest

from rgbnir_jax.data import lidar


@pytest.mark.parametrize("seed", range(40))
def test_filter_equals_bruteforce_on_random_sets(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 1500))
    span = rng.uniform(5, 400)
    pts = np.stack([rng.uniform(0, span, n), rng.uniform(0, span * 0.75, n),
                    rng.uniform(0.5, rng.uniform(1.0, 80.0), n)], axis=1)
    if seed % 3 == 0:
        pts = np.round(pts)  # ties in distance and exact integer disparities
        pts[:, 2] = np.maximum(pts[:, 2], 1)
    fast = lidar.refine_disparity_points(pts, alpha=0.75, beta=0.85)
    np.testing.assert_array_equal(fast, lidar.refine_disparity_points_bruteforce(pts, 0.75, 0.85))
    alt = lidar.refine_disparity_points(pts, alpha=0.5, beta=0.85)  # the release's alpha
    np.testing.assert_array_equal(alt, lidar.refine_disparity_points_bruteforce(pts, 0.5, 0.85))


def test_filter_hand_example():
    # b (d=10) sits 3 px from a (d=20): 3 <= 0.75 * 10 and 10 < 0.85 * 20, so b (the deeper point) is dropped;
    # c is 30 px away from both, d=12: 30 > 0.75 * 12, kept; a is never occluded (largest disparity nearby)
    pts = np.array([[100.0, 100.0, 20.0], [103.0, 100.0, 10.0], [130.0, 100.0, 12.0]])
    np.testing.assert_array_equal(lidar.refine_disparity_points(pts), [True, False, True])
    with pytest.raises(ValueError, match="points"):
        lidar.refine_disparity_points(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="positive"):
        lidar.refine_disparity_points(np.array([[0.0, 0.0, -1.0]]))


def test_filter_on_100k_points():
    """The filter at the released data's scale (its speed is measured by `python -m benchmarks`)."""
    from acquisition.synthetic import procedural_scene

    rng = np.random.default_rng(0)
    disp = procedural_scene(3, 540, 720)["disparity_left"] * 2.0
    idx = rng.choice(disp.size, 100_000, replace=False)
    v, u = np.unravel_index(idx, disp.shape)
    pts = np.stack([u + rng.uniform(-0.5, 0.5, u.size), v + rng.uniform(-0.5, 0.5, u.size), disp[v, u]], 1)
    keep = lidar.refine_disparity_points(pts)
    assert 0.5 < keep.mean() < 1.0
    sub = rng.choice(len(pts), 2000, replace=False)
    assert keep[sub].sum() <= len(sub)


def test_projection_hand_computed():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    calib = {"mtx_left": K, "mtx_right": K, "T": np.array([-100.0, 0, 0])}
    # identity LiDAR->camera: point (0.2, -0.1, 2.0) m -> (200, -100, 2000) mm
    out = lidar.project_lidar(np.array([[0.2, -0.1, 2.0], [0, 0, 0], [0.0, 0.0, -1.0]]), calib,
                              lidar_to_camera=np.eye(4), image_size=(480, 640))
    np.testing.assert_allclose(out["uvd"], [[320 + 500 * 0.1, 240 - 500 * 0.05, 500 * 100 / 2000]], rtol=1e-6)
    np.testing.assert_allclose(out["u_right"], [370 - 25.0])
    np.testing.assert_array_equal(out["index"], [0])  # the zero point and the point behind are dropped
    # the default matrix is the inverse of the release's jai_transform_left
    np.testing.assert_allclose(lidar.DEFAULT_LIDAR_TO_LEFT_MM @ lidar.JAI_TRANSFORM_LEFT_MM, np.eye(4), atol=1e-9)


def test_left_right_consistency_mask():
    dl = np.full((2, 8), 2.0, np.float32)
    dr = np.full((2, 8), 2.0, np.float32)
    dl[0, 5] = 4.0  # its right match at x=1 says 2: inconsistent
    mask = lidar.left_right_consistency(dl, dr, threshold=1.0)
    expect = np.ones((2, 8), bool)
    expect[:, :2] = False  # x - d < 0: out of the right image
    expect[0, 5] = False
    np.testing.assert_array_equal(mask, expect)


def test_sparse_map_and_densifier():
    uvd = np.array([[1.2, 0.9, 5.0], [1.0, 1.0, 7.0], [3.0, 2.0, 2.0]], np.float32)
    m = lidar.sparse_disparity_map(uvd, 3, 4)
    assert m[1, 1] == 7.0 and m[2, 3] == 2.0 and np.isnan(m).sum() == 10
    sample = {"rgb_left": np.zeros((3, 4, 3), np.uint8), "lidar_uvd": uvd}
    dense = lidar.densify(sample, "nearest")
    assert dense.shape == (3, 4) and dense[2, 3] == 2.0 and not np.isnan(dense).any()
    lidar.register_densifier("const", lambda s: np.ones(s["rgb_left"].shape[:2]))
    assert lidar.densify(sample, "const").sum() == 12
    with pytest.raises(ValueError, match="unknown densifier"):
        lidar.densify(sample, "bpnet-missing")
