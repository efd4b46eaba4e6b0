"""Data benchmarks: renderer stereo frames/s (960x540, 20 ambient lights), loader frames/s, LiDAR filter."""

from __future__ import annotations

import tempfile

import jax
import numpy as np

from acquisition.synthetic import prepare_scene, procedural_scene, render_pair, sample_lighting
from benchmarks.common import Case
from rgbnir_jax.data import open_dataset
from rgbnir_jax.data.lidar import refine_disparity_points
from rgbnir_jax.data.sample import write_sample


def _render_case(height: int, width: int):
    def setup():
        s = prepare_scene(procedural_scene(0, height, width))
        p = sample_lighting(jax.random.key(0), "day", float(np.median(s["depth"][0])), n_ambient=20)
        args = tuple(jax.device_put(x) for x in (s["albedo"], s["depth"], s["material"], s["K"], s["baseline"]))
        return render_pair, (jax.random.key(1), *args, p)

    return setup


def _loader_case(frames: int, size):
    def setup():
        root = tempfile.mkdtemp(prefix="rgbnir_bench_")
        write_sample(root, frames=frames, size=size, progress=False)
        ds = open_dataset(root)
        return (lambda: [ds[i] for i in range(len(ds))]), ()

    return setup


def _lidar_case(n: int):
    def setup():
        rng = np.random.default_rng(0)
        disp = procedural_scene(3, 540, 720)["disparity_left"] * 2.0
        idx = rng.choice(disp.size, n, replace=False)
        v, u = np.unravel_index(idx, disp.shape)
        pts = np.stack([u + rng.uniform(-0.5, 0.5, n), v + rng.uniform(-0.5, 0.5, n), disp[v, u]], 1)
        return refine_disparity_points, (pts,)

    return setup


def benchmarks(*, quick: bool) -> list[Case]:
    """Renderer (960x540, or 270x480 when quick), loader over sample frames, LiDAR filter (100k points)."""
    h, w = (270, 480) if quick else (540, 960)
    frames = 4 if quick else 16
    return [
        Case(f"data/render_stereo_{w}x{h}_20lights", _render_case(h, w), repeats=2 if quick else 5,
             units="stereo frames", note="render_pair, jitted, noise and auto-exposure included"),
        Case("data/loader_released_240x320", _loader_case(frames, (240, 320)), repeats=2, units="frames",
             units_per_call=frames, note="PNG + HDF5 + LiDAR projection and filter"),
        Case("data/lidar_filter_100k", _lidar_case(100_000), repeats=3, units="points",
             units_per_call=100_000, note="refine_disparity_points alpha=0.75 beta=0.85"),
    ]
