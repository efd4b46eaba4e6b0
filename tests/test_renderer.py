"""Renderer properties on real SceneFlow crops and procedural scenes (tiny sizes, one compiled shape)."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from conftest import require_shared

from acquisition.synthetic import (FIXED_EXPOSURE, LightingParams, material_albedo, prepare_scene,
                                   procedural_scene, release_tone, render_pair, render_stereo, sample_lighting)
from rgbnir_jax.data.sceneflow import load_sceneflow_frame

H, W = 64, 96


def crop_scene(scene: dict, y0: int, x0: int) -> dict:
    out = {k: scene[k][y0:y0 + H, x0:x0 + W] for k in ("rgb_left", "rgb_right", "disparity_left", "material")}
    K = np.array(scene["K"], float)
    K[0, 2] -= x0
    K[1, 2] -= y0
    # the right crop must show the same surfaces: the left crop's columns shifted by the disparity
    return {**out, "K": K, "baseline": scene["baseline"]}


@pytest.fixture(scope="module")
def sceneflow_scene():
    root = require_shared("data/sceneflow_sampler")
    scene = load_sceneflow_frame(root / "FlyingThings3D", "0006")
    return crop_scene(scene, 150, 500)


def params(scene, preset="indoor", exposure="auto", **changes) -> LightingParams:
    depth = prepare_scene(scene)["depth"][0]
    p = sample_lighting(jax.random.key(3), preset, float(np.median(depth)), noise=False,
                        baseline=float(scene["baseline"]), exposure=exposure)
    return p._replace(**{k: np.float32(v) for k, v in changes.items()})


def test_active_light_reaches_nir_only(sceneflow_scene):
    base = params(sceneflow_scene, "ambient-only", exposure_rgb=1.0, exposure_nir=1.0)
    on = base._replace(active_power=np.float32(0.8))
    off = render_stereo(jax.random.key(0), sceneflow_scene, base)
    lit = render_stereo(jax.random.key(0), sceneflow_scene, on)
    for side in ("left", "right"):
        np.testing.assert_array_equal(lit[f"rgb_{side}"], off[f"rgb_{side}"])
        gain = lit[f"nir_{side}"].astype(int) - off[f"nir_{side}"].astype(int)
        assert gain.min() >= 0 and gain.mean() > 5


def test_doubling_exposure_doubles_signal(sceneflow_scene):
    p1 = params(sceneflow_scene, exposure_rgb=0.4, exposure_nir=3.0)
    p2 = p1._replace(exposure_rgb=np.float32(0.8), exposure_nir=np.float32(6.0))
    a = render_stereo(jax.random.key(0), sceneflow_scene, p1)
    b = render_stereo(jax.random.key(0), sceneflow_scene, p2)
    for name in ("rgb_left", "nir_left", "rgb_right", "nir_right"):
        x, y = a[name].astype(float), b[name].astype(float)
        ok = (y < 255) & (x > 4)  # below saturation, above the rounding floor
        assert ok.mean() > 0.3, name
        # each 8-bit value carries at most 0.5 DN rounding, so 2 * round(s) and round(2 s) differ by <= 1
        assert np.abs(y[ok] - 2 * x[ok]).max() <= 1.0, name


def test_noise_sigma_matches_model():
    scene = procedural_scene(1, H, W)
    p = params(scene, exposure_rgb=0.3, exposure_nir=0.5)._replace(gain_rgb=np.float32(2.0))
    noisy = p._replace(noise_pre=np.float32(2.0), noise_post=np.float32(1.0))
    a = render_stereo(jax.random.key(0), scene, p)["rgb_left"].astype(float)
    b = render_stereo(jax.random.key(1), scene, noisy)["rgb_left"].astype(float)
    ok = (a > 20) & (a < 230)
    # eta1 + g eta2: sigma sqrt(1 + (2 * 2)^2) = 4.12 DN, plus ~0.3 DN of rounding
    assert 3.6 < np.std((b - a)[ok]) < 4.7


def warp_right_to_left(right: np.ndarray, disp: np.ndarray) -> np.ndarray:
    h, w = disp.shape
    x = np.arange(w)[None] - disp
    x0 = np.clip(np.floor(x).astype(int), 0, w - 2)
    f = (x - x0)[..., None]
    rows = np.arange(h)[:, None]
    return right[rows, x0] * (1 - f) + right[rows, x0 + 1] * f


def lr_error(scene, out, key):
    from rgbnir_jax.data.lidar import left_right_consistency

    disp_l = scene["disparity_left"]
    disp_r = out["disparity_right"]
    mask = left_right_consistency(disp_l, disp_r, 0.5)
    mask &= (np.arange(W)[None] - disp_l >= 1)
    warped = warp_right_to_left(out[f"{key}_right"].astype(float), disp_l)
    return np.abs(warped - out[f"{key}_left"].astype(float))[mask], mask


def test_left_right_agree_through_disparity_procedural():
    scene = procedural_scene(2, H, W)
    out = render_stereo(jax.random.key(0), scene, params(scene, "indoor", specular=0.0))
    for key in ("rgb", "nir"):
        err, mask = lr_error(scene, out, key)
        assert mask.mean() > 0.5
        assert np.median(err) <= 2.0 and err.mean() < 4.0, key


@pytest.mark.parametrize("exposure", ["auto", "fixed"])
def test_left_right_agree_through_disparity_sceneflow(sceneflow_scene, exposure):
    p = params(sceneflow_scene, "active-only", exposure, specular=0.0)
    out = render_stereo(jax.random.key(0), sceneflow_scene, p)
    assert out["lighting"]["exposure_mode"] == exposure and out["lighting"]["albedo"] == "material"
    err, mask = lr_error(sceneflow_scene, out, "nir")
    assert mask.mean() > 0.5
    # one reflectance per material class (shared by both views) plus 10 % of SceneFlow's own left and right
    # images, so a few DN of difference remain
    assert np.median(err) <= 4.0 and err.mean() < 10.0
    # a wrong disparity (shifted by 3 px) must agree much worse
    bad = np.abs(warp_right_to_left(out["nir_right"].astype(float), sceneflow_scene["disparity_left"] + 3)
                 - out["nir_left"].astype(float))[mask]
    assert bad.mean() > 1.5 * err.mean()


def test_render_pair_vmaps_and_is_deterministic():
    scenes = [prepare_scene(procedural_scene(s, H, W)) for s in (0, 1)]
    p = params(procedural_scene(0, H, W), "day")
    stack = {k: np.stack([s[k] for s in scenes]) for k in ("albedo", "depth", "material", "K", "baseline")}
    keys = jax.random.split(jax.random.key(0), 2)
    batched = jax.vmap(render_pair, in_axes=(0, 0, 0, 0, 0, 0, None))(
        keys, stack["albedo"], stack["depth"], stack["material"], stack["K"], stack["baseline"], p)
    for i, s in enumerate(scenes):
        single = render_pair(keys[i], s["albedo"], s["depth"], s["material"], s["K"], s["baseline"], p)
        # uint8 after rounding: a vmapped program may round one value the other way on another CPU kind
        diff = np.abs(np.asarray(batched["nir"][i], int) - np.asarray(single["nir"], int))
        assert diff.max() <= 1 and (diff == 0).mean() > 0.999, (diff.max(), (diff == 0).mean())


def test_presets_and_validation():
    scene = procedural_scene(0, H, W)
    dark = render_stereo(jax.random.key(0), scene, "dark-indoor")
    day = render_stereo(jax.random.key(0), scene, "day")
    assert dark["rgb_left"].mean() < 0.5 * day["rgb_left"].mean()
    assert dark["gain_rgb"] > day["gain_rgb"]
    assert dark["nir_left"].shape == (H, W, 1) and dark["nir_left"].dtype == np.uint8
    assert dark["lighting"]["preset"] == "dark-indoor"
    with pytest.raises(ValueError, match="preset"):
        render_stereo(jax.random.key(0), scene, "noon")
    with pytest.raises(ValueError, match="rgb_left"):
        render_stereo(jax.random.key(0), dict(scene, rgb_left=scene["rgb_left"][..., :2]), "day")


def test_procedural_scene_consistent_and_fast():
    import time

    start = time.perf_counter()
    s = procedural_scene(5, H, W)
    assert time.perf_counter() - start < 0.5
    assert s["disparity_left"].min() > 0 and s["disparity_left"].dtype == np.float32
    # a left pixel seen in the right view at x - d shows the same colour and disparity where both agree
    yy, xx = np.mgrid[:H, :W]
    xr = np.round(xx - s["disparity_left"]).astype(int)
    ok = xr >= 0
    same = np.abs(s["disparity_right"][yy[ok], xr[ok]] - s["disparity_left"][ok]) < 0.3
    assert same.mean() > 0.8
    diff = np.abs(s["rgb_right"][yy[ok], xr[ok]].astype(int) - s["rgb_left"][ok].astype(int))[same]
    assert np.median(diff) <= 8
    np.testing.assert_array_equal(procedural_scene(5, H, W)["rgb_left"], s["rgb_left"])


def test_release_tone_is_the_hsv_value_curve():
    import cv2

    rgb = np.array([[[1.0, 0.0, 0.0], [0.5, 0.25, 0.0], [0.0, 0.0, 0.0], [0.2, 0.4, 0.3]]], np.float32)
    toned = np.asarray(release_tone(rgb))
    # hand-computed: V = 1 -> (255 / 512) ** 0.3 = 0.81130; V = 0.5 -> (127.5 / 512) ** 0.3 = 0.65898, the
    # triple scaled by 0.65898 / 0.5; black stays black
    np.testing.assert_allclose(toned[0, 0], [0.81130, 0, 0], atol=1e-5)
    np.testing.assert_allclose(toned[0, 1], [0.65898, 0.32949, 0], atol=1e-5)
    np.testing.assert_array_equal(toned[0, 2], 0)
    # what the release does with OpenCV on 0..255 floats: V -> 255 (V / 512) ** 0.3 in HSV and back
    hsv = cv2.cvtColor(rgb * 255, cv2.COLOR_RGB2HSV)
    hsv[..., 2] = (hsv[..., 2] / 512) ** 0.3 * 255
    np.testing.assert_allclose(toned * 255, cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB), atol=1e-3)


def test_material_albedo_hand_computed():
    # two views of 1 x 3 pixels; material 5 last appears at the right view's pixel 1, material 7 at its pixel 0
    rgb = np.array([[[[1.0, 0.0, 0.0], [0.5, 0.25, 0.0], [0.0, 0.0, 0.0]]],
                    [[[0.5, 0.25, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]]], np.float32)
    mat = np.array([[[5, 7, 5]], [[7, 5, 9]]])
    albedo = np.asarray(material_albedo(rgb, mat))
    toned = np.asarray(release_tone(rgb))
    red, brown = toned[1, 0, 1], toned[1, 0, 0]  # the table rows of materials 5 and 7
    expected = np.array([[[red, brown, red]], [[brown, red, [0.0, 0.0, 0.0]]]]) * 0.9 + 0.1 * toned
    np.testing.assert_allclose(albedo, expected, atol=1e-6)
    np.testing.assert_allclose(albedo[0, 0, 2], 0.9 * np.array([0.81130, 0, 0]), atol=1e-5)  # black pixel, red class
    np.testing.assert_allclose(material_albedo(rgb, mat, table_weight=0.0), toned, atol=1e-6)
    # only the partition into classes matters: renaming the materials changes nothing
    np.testing.assert_array_equal(material_albedo(rgb, np.array([3, 0, 0, 0, 0, 1000, 0, 2, 0, 4])[mat]), albedo)
    with pytest.raises(ValueError, match="material"):
        material_albedo(rgb, mat[:, :, :2])


def test_sceneflow_albedo_is_one_reflectance_per_material(sceneflow_scene):
    prepared = prepare_scene(sceneflow_scene)
    rgb = np.stack([sceneflow_scene["rgb_left"], sceneflow_scene["rgb_right"]]).astype(np.float32) / 255
    base = prepared["albedo"] - 0.1 * np.asarray(release_tone(rgb))  # the material colour term, 0.9 colour[m]
    mats = np.unique(prepared["material"])
    assert len(mats) >= 3
    for m in mats:  # one colour per class, the same in both views
        colours = base[prepared["material"] == m]
        assert np.ptp(colours, axis=0).max() < 1e-5, m
    # with the image as albedo (the former behaviour) a class is far from uniform
    image = prepare_scene(sceneflow_scene, albedo="image")["albedo"]
    np.testing.assert_allclose(image, rgb, atol=1e-6)
    assert max(np.ptp(image[prepared["material"] == m], axis=0).max() for m in mats) > 0.2
    # a procedural scene brings its texture as its albedo
    scene = procedural_scene(0, H, W)
    np.testing.assert_allclose(prepare_scene(scene)["albedo"][0], scene["rgb_left"] / 255.0, atol=1e-6)
    with pytest.raises(ValueError, match="albedo"):
        prepare_scene(sceneflow_scene, albedo="texture")


def linear_nir(albedo):
    """A NIR albedo proportional to the RGB one (the release's formula is not), for the scaling test."""
    return albedo.mean(axis=-1, keepdims=True)


def test_fixed_exposure_is_held_whatever_the_scene():
    scene = procedural_scene(3, H, W)
    dim = dict(scene, albedo_left=scene["albedo_left"] // 2, albedo_right=scene["albedo_right"] // 2)
    key = jax.random.key(7)
    drawn = render_stereo(key, scene, "indoor", exposure="fixed")
    assert drawn["lighting"]["exposure_mode"] == "fixed"
    for band in ("rgb", "nir"):
        lo, hi = FIXED_EXPOSURE["indoor"][band]
        assert lo <= drawn[f"exposure_{band}"] <= hi, band
    fixed_p = params(scene, "indoor", "fixed", specular=0.0)  # no specular: the signal is albedo x irradiance
    fixed = [render_stereo(key, s, fixed_p, nir_albedo_fn=linear_nir) for s in (scene, dim)]
    auto = [render_stereo(key, s, fixed_p._replace(exposure_rgb=np.float32(0.0))) for s in (scene, dim)]
    # the same exposure and gain for the bright and the dim scene: half the albedo gives half the signal
    for name in ("exposure_rgb", "exposure_nir", "gain_rgb", "gain_nir"):
        assert fixed[0][name] == fixed[1][name], name
    for img in ("rgb_left", "nir_right"):
        a, b = fixed[0][img].astype(float), fixed[1][img].astype(float)
        ok = (a > 10) & (a < 250)
        assert ok.mean() > 0.3 and np.abs(b[ok] - a[ok] / 2).max() <= 1.5, img
    # auto-exposure meters the dim scene up instead (about twice the exposure, the same brightness)
    assert 1.8 < auto[1]["exposure_rgb"] / auto[0]["exposure_rgb"] < 2.2
    assert abs(auto[1]["rgb_left"].mean() - auto[0]["rgb_left"].mean()) < 3
    # the other draws of the lighting do not depend on the exposure mode
    pf, pa = (sample_lighting(key, "night", 2.0, exposure=e) for e in ("fixed", "auto"))
    assert float(pa.exposure_rgb) == 0.0 and float(pf.exposure_rgb) > 0
    np.testing.assert_array_equal(pf.ambient_pos, pa.ambient_pos)
    assert float(pf.gain_nir) == float(pa.gain_nir)
    with pytest.raises(ValueError, match="exposure"):
        render_stereo(key, scene, "day", exposure="manual")
