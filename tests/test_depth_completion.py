"""Depth completion (classical, shape prior, diffusion loading) and the room's D435-like wrist noise.

Simulator checks use one 640x480 room (seed 0); ground-truth segmentation places the simulated
dropouts and scores, the completers never see it (the shape prior's mask comes from the RGB).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from tamma_lerobot.perception.depth_completion import (
    ClassicalCompleter,
    DepthCompletionError,
    DiffusionDepthCompleter,
    ShapePriorCompleter,
    check_depth,
    flood_fill_mask,
    make_completer,
)
from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics


# ---- input checks ---------------------------------------------------------------------------
def _plane_depth(H=60, W=80):
    v = np.arange(H, dtype=np.float32)[:, None]
    u = np.arange(W, dtype=np.float32)[None, :]
    return (0.8 + 0.002 * v + 0.001 * u).astype(np.float32)


@pytest.mark.parametrize(
    "comp", [ClassicalCompleter(), ClassicalCompleter(method="ip_basic"), ShapePriorCompleter()]
)
def test_bad_inputs_raise_one_line_errors(comp):
    d = _plane_depth()
    with pytest.raises(DepthCompletionError, match="all zero"):
        comp.complete(np.zeros_like(d))
    bad = d.copy()
    bad[3, 4] = np.nan
    with pytest.raises(DepthCompletionError, match="NaN/inf"):
        comp.complete(bad)
    bad[3, 4] = np.inf
    with pytest.raises(DepthCompletionError, match="NaN/inf"):
        comp.complete(bad)
    with pytest.raises(DepthCompletionError, match="negative"):
        comp.complete(-d)
    with pytest.raises(DepthCompletionError, match="float metres"):
        comp.complete((d * 1000).astype(np.uint16))
    with pytest.raises(DepthCompletionError, match="shape"):
        comp.complete(d.ravel())
    with pytest.raises(DepthCompletionError, match="rgb has shape"):
        comp.complete(d, rgb=np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(DepthCompletionError, match="mask has shape"):
        comp.complete(d, mask=np.zeros((10, 10), bool))
    with pytest.raises(DepthCompletionError, match="intrinsics describe"):
        comp.complete(d, intrinsics=PinholeIntrinsics(100, 100, 40, 30, 40, 30))
    with pytest.raises(DepthCompletionError, match="4x4"):
        comp.complete(d, T_map_cam=np.eye(3))
    with pytest.raises(DepthCompletionError, match="None"):
        check_depth(None)


def test_make_completer_and_methods():
    assert isinstance(make_completer("classical"), ClassicalCompleter)
    with pytest.raises(DepthCompletionError, match="unknown depth completer"):
        make_completer("magic")
    with pytest.raises(DepthCompletionError, match="method"):
        ClassicalCompleter(method="bilateral")
    with pytest.raises(DepthCompletionError, match="on_failure"):
        ShapePriorCompleter(on_failure="ignore")


@pytest.mark.parametrize("method", ["stereo_scanline", "ip_basic"])
def test_classical_fills_holes_on_a_smooth_surface(method):
    rng = np.random.default_rng(0)
    clean = _plane_depth(120, 160)
    noisy = clean.copy()
    holes = rng.random(clean.shape) < 0.15
    holes[40:46, 60:70] = True  # one larger blob
    noisy[holes] = 0
    out = ClassicalCompleter(method=method).complete(noisy)
    assert out.dtype == np.float32 and out.shape == clean.shape
    assert (out > 0).all()
    np.testing.assert_array_equal(out[~holes], clean[~holes])  # measured pixels kept
    mae = np.abs(out - clean)[holes].mean()
    # a sloped plane (1-2 mm per pixel): interpolation is near exact; near-preferring dilation is biased
    # by up to its kernel radius times the slope
    assert mae < (0.001 if method == "stereo_scanline" else 0.006), mae


# ---- simulator ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def room(room_sims):
    sim = room_sims.get("three_tables", seed=0, width=640, height=480)  # the session's (tests/conftest.py)
    return sim, {o["name"]: o for o in sim.ground_truth_objects()}


def _view(room, name, az=0.0):
    from tamma_lerobot.sim.tamma_room.sensor_noise import wrist_like_view

    sim, gt = room
    f = wrist_like_view(sim, name, azimuth_offset_rad=az, ground_truth=gt)
    return f, PinholeIntrinsics.from_dict(f["intrinsics"])


def _seed_pixel(f, intr, p_map):
    T = f["T_map_cam"]
    pc = (np.asarray(p_map) - T[:3, 3]) @ T[:3, :3]
    return pc[0] / pc[2] * intr.fx + intr.cx, pc[1] / pc[2] * intr.fy + intr.cy


def test_room_noise_drops_glass_and_is_seeded(room):
    from tamma_lerobot.sim.tamma_room.sensor_noise import MATERIALS, material_mask, noisy_depth

    sim, _ = room
    assert MATERIALS["bottle"][0] == "glass" and MATERIALS["pot"][0] == "steel"
    f, _ = _view(room, "bottle")
    bottle = material_mask(sim, f["T_map_cam"], ["bottle"])
    assert bottle.sum() > 2000
    a = noisy_depth(sim, f, np.random.default_rng(3))
    b = noisy_depth(sim, f, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.float32 and a.shape == f["depth"].shape
    assert (a[bottle] == 0).mean() > 0.9  # glass: almost no depth
    other = (f["depth"] > 0) & ~bottle
    assert 0.6 < (a[other] > 0).mean() < 0.99  # diffuse surfaces: edge holes, shadow and speckle only
    ok = other & (a > 0)
    rel = np.abs(a[ok] - f["depth"][ok]) / f["depth"][ok]
    assert np.median(rel) < 0.004  # axial noise (0.36 % of z at 1 m) + 1 mm quantisation
    c = noisy_depth(sim, f, np.random.default_rng(3), transparent=())
    assert (c[bottle] > 0).mean() > 0.5  # bottle not glass: its pixels keep depth
    with pytest.raises(ValueError, match="probabilities"):
        noisy_depth(sim, f, np.random.default_rng(0), transparent={"bottle": 2.0})


def test_classical_lowers_mae_on_sensor_holes(room):
    from tamma_lerobot.sim.tamma_room.sensor_noise import noisy_depth

    sim, _ = room
    f, intr = _view(room, "red_cup")
    clean = f["depth"]
    noisy = noisy_depth(sim, f, np.random.default_rng(0), transparent=())
    holes = (noisy == 0) & (clean > 0)
    assert holes.mean() > 0.02
    before = clean[holes].mean()  # a hole reads 0
    scan = np.abs(ClassicalCompleter().complete(noisy, intrinsics=intr) - clean)[holes]
    ipb = np.abs(ClassicalCompleter(method="ip_basic").complete(noisy, intrinsics=intr) - clean)[holes]
    assert np.median(scan) < 0.02 and np.median(ipb) < 0.15
    assert scan.mean() < 0.2 * before and ipb.mean() < 0.5 * before
    # the stereo-aware fill beats the near-preferring morphology on D435 holes (shadows)
    assert scan.mean() < ipb.mean() and np.median(scan) < np.median(ipb)


@pytest.mark.parametrize("name", ["bottle", "red_cup"])
def test_shape_prior_recovers_a_transparent_object(room, name):
    from tamma_lerobot.sim.tamma_room.sensor_noise import material_mask, noisy_depth

    sim, gt = room
    f, intr = _view(room, name)
    clean = f["depth"]
    noisy = noisy_depth(
        sim, f, np.random.default_rng(1), transparent={name: 1.0 if name == "red_cup" else 0.97}
    )
    obj = material_mask(sim, f["T_map_cam"], [name]) & (clean > 0)  # scoring only
    assert (noisy[obj] == 0).mean() > 0.9
    mask = flood_fill_mask(f["rgb"], _seed_pixel(f, intr, gt[name]["centre"]))  # from the RGB
    assert (mask & obj).sum() / (mask | obj).sum() > 0.6
    classical = [
        np.abs(c.complete(noisy, intrinsics=intr) - clean)[obj].mean()
        for c in (ClassicalCompleter(), ClassicalCompleter(method="ip_basic"))
    ]
    sp = ShapePriorCompleter()
    out = sp.complete(
        noisy,
        rgb=f["rgb"],
        mask=mask,
        intrinsics=intr,
        T_map_cam=f["T_map_cam"],
        category=gt[name]["category"],
    )
    assert "fallback" not in sp.last_report, sp.last_report
    mae = np.abs(out - clean)[obj].mean()
    assert mae < 0.025, (mae, classical)
    assert mae < 0.3 * min(classical), (mae, classical)
    assert sp.last_report["iou"] > 0.7
    T = sp.last_report["T_map_obj"]  # the fitted template doubles as a pose estimate
    assert np.linalg.norm(T[:2, 3] - gt[name]["T_map_obj"][:2, 3]) < 0.015
    assert abs(sp.last_report["size"][2] - gt[name]["size"][2]) < 0.015
    # the fitted scale is an estimate near the catalogue shape, not a copy
    assert 0.8 < sp.last_report["params"]["scale_xy"] < 1.25
    outside = ~mask & (noisy > 0)
    np.testing.assert_array_equal(out[outside], noisy[outside])


def test_shape_prior_falls_back_or_raises():
    d = _plane_depth()
    intr = PinholeIntrinsics(100, 100, 40, 30, 80, 60)
    sp = ShapePriorCompleter()
    out = sp.complete(d, intrinsics=intr)  # no mask / category: classical, and it says why
    assert "mask" in sp.last_report["fallback"] and "category" in sp.last_report["fallback"]
    np.testing.assert_array_equal(out, d)
    with pytest.raises(DepthCompletionError, match="shape-prior completion failed"):
        ShapePriorCompleter(on_failure="raise").complete(d, intrinsics=intr)
    mask = np.zeros(d.shape, bool)
    mask[20:30, 30:40] = True
    with pytest.raises(DepthCompletionError, match="unknown category"):
        sp.complete(d, mask=mask, intrinsics=intr, category="teapot")
    # a camera looking level at a wall: no support plane under gravity, the fallback names it
    T = np.eye(4)
    T[:3, :3] = np.array(
        [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]
    )  # columns: cam x, y, z in the map
    sp.complete(d, mask=mask, intrinsics=intr, T_map_cam=T, category="cup")
    assert "no support plane" in sp.last_report["fallback"]


def test_flood_fill_mask_errors():
    rgb = np.zeros((40, 50, 3), np.uint8)
    with pytest.raises(DepthCompletionError, match="outside"):
        flood_fill_mask(rgb, (60, 10))
    with pytest.raises(DepthCompletionError, match="spreads over"):
        flood_fill_mask(rgb, (10, 10))  # one colour everywhere


# ---- diffusion backend ------------------------------------------------------------------------
def test_diffusion_needs_local_weights(tmp_path):
    missing = tmp_path / "no_such_dir"
    with pytest.raises(DepthCompletionError, match="huggingface-cli download") as e:
        DiffusionDepthCompleter(missing)
    assert str(missing) in str(e.value) and "\n" not in str(e.value)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DepthCompletionError, match=r"model_index\.json"):
        DiffusionDepthCompleter(empty)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "model_index.json").write_text(json.dumps({"_class_name": "MarigoldDepthPipeline"}))
    comp = DiffusionDepthCompleter(broken)  # the directory is only read on first use
    with pytest.raises(DepthCompletionError, match=re.escape(str(broken))):
        comp.load()


def _tiny_marigold(path):
    """A randomly initialised, tiny MarigoldDepthPipeline saved to ``path`` (no download)."""
    import torch
    from diffusers import AutoencoderKL, DDIMScheduler, MarigoldDepthPipeline, UNet2DConditionModel
    from transformers import CLIPTextConfig, CLIPTextModel, CLIPTokenizer

    torch.manual_seed(0)
    unet = UNet2DConditionModel(
        block_out_channels=(8, 16),
        layers_per_block=1,
        sample_size=16,
        in_channels=8,
        out_channels=4,
        down_block_types=("DownBlock2D", "CrossAttnDownBlock2D"),
        up_block_types=("CrossAttnUpBlock2D", "UpBlock2D"),
        cross_attention_dim=8,
        norm_num_groups=4,
        attention_head_dim=2,
    )
    vae = AutoencoderKL(
        block_out_channels=(8, 16),
        in_channels=3,
        out_channels=3,
        down_block_types=("DownEncoderBlock2D",) * 2,
        up_block_types=("UpDecoderBlock2D",) * 2,
        latent_channels=4,
        norm_num_groups=4,
        sample_size=32,
    )
    sched = DDIMScheduler(
        beta_schedule="scaled_linear", prediction_type="v_prediction", timestep_spacing="trailing"
    )
    te = CLIPTextModel(
        CLIPTextConfig(
            vocab_size=10,
            hidden_size=8,
            intermediate_size=16,
            num_hidden_layers=1,
            num_attention_heads=2,
            max_position_embeddings=16,
            bos_token_id=0,
            eos_token_id=1,
            pad_token_id=1,
        )
    )
    tok_dir = path.parent / "tok"
    tok_dir.mkdir()
    (tok_dir / "vocab.json").write_text(json.dumps({"<|startoftext|>": 0, "<|endoftext|>": 1, "a</w>": 2}))
    (tok_dir / "merges.txt").write_text("#version: 0.2\n")
    tok = CLIPTokenizer(str(tok_dir / "vocab.json"), str(tok_dir / "merges.txt"), model_max_length=16)
    pipe = MarigoldDepthPipeline(
        unet=unet,
        vae=vae,
        scheduler=sched,
        text_encoder=te,
        tokenizer=tok,
        prediction_type="depth",
        scale_invariant=True,
        shift_invariant=True,
        default_denoising_steps=1,
        default_processing_resolution=32,
    )
    pipe.save_pretrained(path)


def test_diffusion_loads_a_tiny_local_pipeline(tmp_path):
    """Needs `transformers` (MarigoldDepthPipeline's text encoder); skipped where it is not installed."""
    pytest.importorskip("transformers")
    _tiny_marigold(tmp_path / "marigold")
    comp = DiffusionDepthCompleter(tmp_path / "marigold", num_inference_steps=1, processing_resolution=32)
    H, W = 24, 32
    clean = _plane_depth(H, W)
    noisy = clean.copy()
    noisy[8:14, 10:20] = 0
    rgb = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    out = comp.complete(noisy, rgb=rgb)
    assert out.shape == (H, W) and out.dtype == np.float32 and np.isfinite(out).all()
    assert (out[8:14, 10:20] > 0).all()  # holes filled (random weights: values are not meaningful)
    np.testing.assert_array_equal(out[noisy > 0], noisy[noisy > 0])
    with pytest.raises(DepthCompletionError, match="rgb"):
        comp.complete(noisy)


def test_a_depth_hole_is_fitted_without_the_sensor_s_dropout_band(room):
    """A glass bottle seen as a depth hole: the hole holds the bottle and the D435's band around it
    (edge holes both sides of the discontinuity, the stereo shadow on its left). A template fitted to
    the whole hole came out ~30 % wide (dev pour room 402: a 67 mm bottle estimated 87 mm, so no grasp
    fitted it); with ``mask_kind="depth_hole"`` the band is taken off before the fit."""
    import cv2

    from tamma_lerobot.sim.tamma_room.sensor_noise import material_mask, noisy_depth

    sim, gt = room
    f, intr = _view(room, "bottle")
    # the scan's resolution (320x240), where the band is a larger share of the bottle
    rgb = cv2.resize(f["rgb"], (320, 240), interpolation=cv2.INTER_AREA)
    f2 = {**f, "depth": cv2.resize(f["depth"], (320, 240), interpolation=cv2.INTER_NEAREST), "rgb": rgb,
          "intrinsics": {**f["intrinsics"], "fx": intr.fx / 2, "fy": intr.fy / 2, "cx": intr.cx / 2,
                         "cy": intr.cy / 2, "width": 320, "height": 240}}
    intr2 = PinholeIntrinsics.from_dict(f2["intrinsics"])
    noisy = noisy_depth(sim, f2, np.random.default_rng(2), transparent={"bottle": 1.0})
    obj = cv2.resize(material_mask(sim, f["T_map_cam"], ["bottle"]).astype(np.uint8), (320, 240),
                     interpolation=cv2.INTER_NEAREST).astype(bool)
    near = cv2.dilate(obj.astype(np.uint8), np.ones((15, 15), np.uint8)).astype(bool)
    _, lab = cv2.connectedComponents(((noisy == 0) & near).astype(np.uint8))
    hole = lab == np.bincount(lab[obj & (lab > 0)]).argmax()
    assert hole.sum() > 1.2 * obj.sum()  # the hole is wider than the bottle
    width = float(gt["bottle"]["size"][0])
    got = {}
    for kind in ("object", "depth_hole"):
        sp = ShapePriorCompleter()
        sp.complete(noisy, rgb=rgb, mask=hole, intrinsics=intr2, T_map_cam=f2["T_map_cam"], category="bottle",
                    mask_kind=kind)
        assert "fallback" not in sp.last_report, sp.last_report
        got[kind] = sp.last_report["size"][0]
    assert got["object"] > 1.12 * width, (got, width)  # the band taken for glass
    assert abs(got["depth_hole"] - width) < 0.08 * width, (got, width)
    with pytest.raises(DepthCompletionError, match="mask_kind"):
        ShapePriorCompleter().complete(noisy, mask=hole, intrinsics=intr2, T_map_cam=f2["T_map_cam"],
                                       category="bottle", mask_kind="hole")
