"""The built-in test sequence: procedural scenes rendered under each lighting preset, with dense ground truth.

`ProceduralSequence(frames_per_condition, size, seed)` behaves like `rgbnir_jax.data.open_dataset(...)`: `len()`
and `[i]` -> an item of the data contract (`rgb_left`, `rgb_right` (H, W, 3) uint8, `nir_left`, `nir_right`
(H, W, 1) uint8, `frame_id`, `condition`, `disparity` (H, W) float32 px, `lidar_uvd` (M, 3), `calibration`).

The same `frames_per_condition` scenes are rendered under every preset (day, night, indoor, dark-indoor), so
the conditions differ only in the lighting: a paired comparison.  Items are rendered on access (deterministic
from `seed`; the last 16 frames rendered are kept in memory, so that a process evaluating several models on
one sequence renders each frame once; each access returns its own copy).  `lidar_uvd` holds `lidar_points`
pixels drawn from the dense ground truth (a stand-in for the real set's LiDAR, so that the depth metrics run on
the built-in sequence too).
By default the scenes are seen through the released rig's geometry at 240 x 320 (`rgbnir_jax.contract.RIG_*`:
133 mm baseline, focal length 1.2 x the width, depths of 1.2-30 m), so that disparity and depth errors rank
methods as on the real data; `geometry="toy"` is the earlier sequence's (fx = W, B = 0.1 m).
"""

from __future__ import annotations

import copy
import functools

import jax
import numpy as np

from acquisition.synthetic import procedural_scene, render_stereo
from rgbnir_jax.contract import CONDITIONS, SCENE_GEOMETRIES

# 240 x 320: RAFT-Stereo's 1/8-scale features get 30 x 40 cells (at 120 x 160 they had 15 x 20)
DEFAULT_SIZE = (240, 320)


@functools.lru_cache(maxsize=8)
def _scene(seed: int, height: int, width: int, geometry: str) -> dict:
    return procedural_scene(seed, height, width, geometry=geometry)


class ProceduralSequence:
    """Procedural RGB-NIR stereo frames; frame i is scene `i % frames_per_condition` under condition
    `CONDITIONS[i // frames_per_condition]` (restricted to `conditions`).

    Args:
      frames_per_condition: scenes per lighting preset (>= 1).
      size: (height, width) in pixels (each >= 32).
      seed: scene and noise seed.
      conditions: subset of `CONDITIONS` to render.
      lidar_points: LiDAR-like points per frame sampled from the ground truth (0: none).
      geometry: "rig" (the released rig's focal length scaled to the width and its 133 mm baseline, layers at
        1.2-30 m: `rgbnir_jax.contract.RIG_*`) or "toy" (disparities scaled to the width, fx = W, B = 0.1 m,
        0.5-6 m: the earlier, smaller sequence).
    """

    def __init__(self, frames_per_condition: int = 4, size=DEFAULT_SIZE, seed: int = 0,
                 conditions=CONDITIONS, lidar_points: int = 2000, geometry: str = "rig"):
        if int(frames_per_condition) < 1:
            raise ValueError(f"frames_per_condition must be >= 1, got {frames_per_condition!r}")
        if len(size) != 2 or min(int(s) for s in size) < 32:
            raise ValueError(f"size must be (height, width), each >= 32, got {size!r}")
        bad = [c for c in conditions if c not in CONDITIONS]
        if bad or not conditions:
            raise ValueError(f"conditions must be a non-empty subset of {CONDITIONS}, got {conditions!r}")
        if geometry not in SCENE_GEOMETRIES:
            raise ValueError(f"geometry must be one of {SCENE_GEOMETRIES}, got {geometry!r}")
        if int(lidar_points) < 0:
            raise ValueError(f"lidar_points must be >= 0, got {lidar_points!r}")
        self.frames_per_condition = int(frames_per_condition)
        self.size = (int(size[0]), int(size[1]))
        self.seed = int(seed)
        self.conditions = tuple(conditions)
        self.lidar_points = int(lidar_points)
        self.geometry = geometry

    def __len__(self) -> int:
        return self.frames_per_condition * len(self.conditions)

    def describe(self) -> str:
        """One line naming the sequence (also its identity for resuming)."""
        h, w = self.size
        # "toy" keeps the line the sequence had before the rig's geometry, so that results made with it are
        # recognised (and those of the rig's are not mistaken for them)
        rig = ", the rig's geometry" if self.geometry == "rig" else ""
        return (f"procedural sequence: {self.frames_per_condition} scenes x {len(self.conditions)} conditions "
                f"({', '.join(self.conditions)}), {h}x{w} px{rig}, seed {self.seed}")

    def __getitem__(self, index: int) -> dict:
        if not -len(self) <= index < len(self):
            raise IndexError(f"frame {index} out of range for {len(self)} frames")
        index %= len(self)

        condition = self.conditions[index // self.frames_per_condition]
        scene_index = index % self.frames_per_condition
        return copy.deepcopy(_rendered(self.seed, self.size, self.geometry, self.lidar_points, condition,
                                       scene_index))


@jax.jit
def _frame_key(seed, scene_index, condition_index) -> jax.Array:
    """The key frame (scene, condition) is rendered with: one small program, not one per random-number step."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), scene_index), condition_index)


@functools.lru_cache(maxsize=16)
def _rendered(seed: int, size: tuple[int, int], geometry: str, lidar_points: int, condition: str,
              scene_index: int) -> dict:
    """One frame of the sequence (`ProceduralSequence.__getitem__`'s item), rendered."""
    scene = _scene(seed * 1000 + scene_index, *size, geometry)
    views = render_stereo(_frame_key(seed, scene_index, CONDITIONS.index(condition)), scene, condition)
    K = np.asarray(scene["K"], np.float64)
    disparity = np.asarray(scene["disparity_left"], np.float32)
    rng = np.random.default_rng([seed, scene_index])
    v = rng.integers(0, size[0], lidar_points)
    u = rng.integers(0, size[1], lidar_points)
    lidar_uvd = np.stack([u, v, disparity[v, u]], axis=1).astype(np.float32)
    return {
        "rgb_left": views["rgb_left"], "rgb_right": views["rgb_right"],
        "nir_left": views["nir_left"], "nir_right": views["nir_right"],
        "frame_id": f"{condition}-{scene_index:03d}", "condition": condition,
        "disparity": disparity, "lidar_uvd": lidar_uvd,
        "calibration": {"fx": float(K[0, 0]), "baseline_m": float(scene["baseline"]), "K_left": K, "K_right": K},
    }
