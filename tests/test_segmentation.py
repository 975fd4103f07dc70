"""Segmentation backends: colour names, shape categories, the classical segmenter against the simulator's
ground-truth masks, the oracle, the U-Net's training and weights, and the open-vocabulary loader."""

import math

import numpy as np
import pytest

from tamma_lerobot.perception.segmentation import (
    CATEGORIES,
    PALETTE,
    SegmentationError,
    ViewSegmentation,
    get_segmenter,
)
from tamma_lerobot.perception.segmentation.classical import (
    ClassicalSegmenter,
    category_scores,
    colour_name,
    colour_scores,
    shape_features,
)


@pytest.fixture(scope="module")
def scan():
    from tamma_lerobot.sim.tamma_room import TammaRoomSim
    from tamma_lerobot.sim.tamma_room.scan import sim_scan

    sim = TammaRoomSim(layout="three_tables", seed=0, width=320, height=240)
    views = sim_scan(sim, n_views=8, room_views=0)
    yield sim, views
    sim.close()


def _px(rgb, n=200):
    return np.tile(np.array(rgb, np.uint8)[None], (n, 1))


@pytest.mark.parametrize(
    "rgb,name",
    [
        ((220, 30, 25), "red"),
        ((255, 120, 190), "pink"),
        ((245, 130, 20), "orange"),
        ((240, 205, 25), "yellow"),
        ((30, 160, 55), "green"),
        ((30, 75, 215), "blue"),
        ((130, 40, 200), "purple"),
        ((110, 70, 40), "brown"),
        ((240, 240, 235), "white"),
        ((120, 120, 124), "grey"),
        ((20, 20, 22), "black"),
        ((140, 140, 136), "white"),  # a white surface in shade: its lit part below decides
    ],
)
def test_colour_names_cover_the_palette(rgb, name):
    px = _px(rgb)
    if rgb == (140, 140, 136):  # shaded white mug: mostly mid-grey, a lit rim
        px = np.concatenate([px, _px((235, 235, 230), 40)])
    assert colour_name(colour_scores(px)) == name
    assert abs(sum(colour_scores(px).values()) - 1) < 1e-6 and set(colour_scores(px)) == set(PALETTE)


def test_a_coloured_object_with_white_and_black_parts_keeps_its_colour():
    car = np.concatenate([_px((215, 30, 25), 80), _px((240, 240, 240), 90), _px((25, 25, 25), 60)])
    assert colour_name(colour_scores(car)) == "red"
    pot = np.concatenate([_px((85, 86, 90), 300), _px((20, 20, 20), 30)])  # the grey pot in its light
    assert colour_name(colour_scores(pot)) == "grey"


def _cylinder(r, h, hollow, n=4000, rng=None):
    rng = rng or np.random.default_rng(0)
    a = rng.uniform(0, 2 * math.pi, n)
    z = rng.uniform(0, h, n)
    side = np.c_[r * np.cos(a), r * np.sin(a), z]
    rr = r * np.sqrt(rng.uniform(0, 1, n // 2))
    b = rng.uniform(0, 2 * math.pi, n // 2)
    cap = np.c_[rr * np.cos(b), rr * np.sin(b), np.full(n // 2, 0.006 if hollow else h)]
    if hollow:  # the inside bottom is hidden from oblique views: only the rim ring and the walls
        cap = cap[rr > 0.9 * r]
    return np.concatenate([side, cap]) + [1.0, 2.0, 0.75]


def _box(lx, ly, lz, n=4000, rng=None):
    rng = rng or np.random.default_rng(0)
    p = rng.uniform(-0.5, 0.5, (n, 3)) * [lx, ly, lz]
    face = rng.integers(0, 5, n)  # four sides and the top (the bottom is on the table)
    for i, (ax, sgn) in enumerate([(0, 1), (0, -1), (1, 1), (1, -1), (2, 1)]):
        p[face == i, ax] = sgn * [lx, ly, lz][ax] / 2
    return p + [0.3, -0.2, 0.75 + lz / 2]


def _car(rng=None):
    """A toy car's surfaces: a 10 x 5.2 cm chassis 2.4 cm deep on wheels, a 5 x 4.4 cm cabin on it."""
    chassis = _box(0.10, 0.052, 0.024, rng=rng) + [0, 0, 0.005]
    cabin = _box(0.05, 0.044, 0.024, n=2000, rng=rng) + [-0.008, 0, 0.029]
    under = (np.abs(chassis[:, 0] - 0.292) < 0.025) & (np.abs(chassis[:, 1] + 0.2) < 0.022)
    return np.concatenate([chassis[~(under & (chassis[:, 2] > chassis[:, 2].max() - 1e-6))], cabin])


@pytest.mark.parametrize(
    "points,expect",
    [
        (lambda: _cylinder(0.036, 0.09, True), "cup"),
        (lambda: _cylinder(0.033, 0.21, False), "bottle"),
        (lambda: _box(0.05, 0.05, 0.05), "cube"),
        (lambda: _box(0.09, 0.06, 0.03), "sponge"),
        (lambda: _box(0.30, 0.22, 0.12) * [1, 1, 1], "basket"),
        # sizes outside the train family's (cubes of 4-6 cm): the proportions decide, not the size
        (lambda: _box(0.07, 0.07, 0.07), "cube"),
        (lambda: _box(0.032, 0.032, 0.032), "cube"),
        (lambda: _cylinder(0.029, 0.075, True), "cup"),
        (lambda: _car(), "toy"),  # a toy car: a chassis and a cabin, whose top is not flat
        # a test-split cuboid as flat as a sponge, a 7 cm block nearer a toy car's size: flat tops
        (lambda: _box(0.07, 0.065, 0.055), "cube"),
    ],
)
def test_shape_categories_of_synthetic_primitives(points, expect):
    pts = points()
    if expect == "basket":  # open box: walls only, no lid
        c = pts.mean(0)
        pts = pts[pts[:, 2] < pts[:, 2].max() - 1e-6]
        pts = np.concatenate(
            [pts, c + np.random.default_rng(1).uniform(-1, 1, (500, 3)) * [0.14, 0.1, 0] - [0, 0, 0.055]]
        )
    f = shape_features(pts, 0.75)
    scores, _ = category_scores(f)
    assert max(scores, key=scores.get) == expect, (f, scores)
    assert set(scores) == set(CATEGORIES)


def test_shape_features_measure_size_and_hollowness():
    f = shape_features(_cylinder(0.036, 0.09, True), 0.75)
    assert abs(f["length"] - 0.072) < 0.004 and abs(f["height"] - 0.09) < 0.003 and f["hollow"] > 0.8
    g = shape_features(_box(0.05, 0.05, 0.05), 0.75)
    assert abs(g["length"] - 0.05) < 0.003 and g["hollow"] < 0.2 and g["fill"] > 0.95


def test_classical_masks_match_the_simulator_masks(scan):
    sim, views = scan
    seg = ClassicalSegmenter()
    objects = set(sim.object_specs)
    purity, recall_hits, recall_n, plane_err = [], 0, 0, []
    heights = {t["name"]: t["height"] for t in sim.ground_truth_tables()}
    for v in views[::2]:
        res = seg.segment(v)
        assert isinstance(res, ViewSegmentation) and res.backend == "classical" and res.shape_category
        gt = sim.view_segmentation(v)
        names = np.array(gt["label_names"])[gt["labels"]]
        for m in res.masks:
            assert m.mask.shape == v.depth.shape and m.mask.dtype == bool
            assert m.colour in PALETTE and m.category in CATEGORIES and 0 < m.confidence <= 1
            vals, cnt = np.unique(names[m.mask], return_counts=True)
            purity.append(cnt.max() / cnt.sum())
        for obj in objects:
            g = names == obj
            if g.sum() < 300:
                continue
            recall_n += 1
            ious = [(m.mask & g).sum() / (m.mask | g).sum() for m in res.masks]
            recall_hits += int(max(ious, default=0) >= 0.6)
        # the support plane of the view's table is at the table's height
        if res.planes:
            best = min(res.planes, key=lambda p: abs(p.height - heights[v.subscene]))
            plane_err.append(abs(best.height - heights[v.subscene]))
    assert len(purity) > 20 and np.mean(purity) > 0.97
    assert recall_n > 20 and recall_hits / recall_n > 0.9, f"{recall_hits}/{recall_n}"
    assert len(plane_err) > 8 and max(plane_err) < 0.005


def test_the_floor_and_an_empty_view_give_no_objects(scan):
    sim, views = scan
    v = views[0]
    empty = type(v)(v.rgb.copy(), np.zeros_like(v.depth), v.T_map_cam, v.intrinsics, v.subscene)
    assert ClassicalSegmenter().segment(empty).masks == []
    floor = type(v)(v.rgb.copy(), np.full_like(v.depth, 0.8), v.T_map_cam, v.intrinsics, v.subscene)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down from 0.8 m: a plane at z = 0 (the floor)
    T[2, 3] = 0.8
    floor.T_map_cam = T
    res = ClassicalSegmenter().segment(floor)
    assert res.masks == [] and res.planes == []


def test_oracle_segmenter_is_ground_truth(scan):
    sim, views = scan
    seg = get_segmenter("oracle", sim=sim)
    res = seg.segment(views[2])
    gt = sim.view_segmentation(views[2])
    names = np.array(gt["label_names"])
    specs = sim.object_specs
    assert res.masks and res.backend == "oracle"
    for m in res.masks:
        name = m.meta["name"]
        assert np.array_equal(m.mask, names[gt["labels"]] == name)
        assert m.category == specs[name].category and m.colour == specs[name].colour
    est = get_segmenter("oracle", sim=sim, labels="estimated").segment(views[2])
    assert est.shape_category and len(est.masks) == len(res.masks)


def test_get_segmenter_names():
    assert get_segmenter("classical").name == "classical"
    with pytest.raises(ValueError, match="classical, unet, open_vocab or oracle"):
        get_segmenter("sam3")


# ---- U-Net ---------------------------------------------------------------------------------------


def test_unet_trains_a_few_steps_and_its_weights_round_trip(tmp_path, scan):
    import torch

    from tamma_lerobot.perception.segmentation import unet as U
    from tamma_lerobot.sim.tamma_room.segmentation_data import dataset_from_views

    sim, views = scan
    data = dataset_from_views(sim, views[:6], size=(80, 60))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # two busy cores shared with other jobs: more threads only thrash
    try:
        _train_and_round_trip(U, data, tmp_path)
    finally:
        torch.set_num_threads(threads)


def _train_and_round_trip(U, data, tmp_path):
    import torch

    assert data["x"].shape[1:] == (5, 60, 80) and data["y"].max() < len(U.CLASSES)
    assert (data["y"] >= 2).any() and data["b"].any()  # objects and their boundaries are labelled
    torch.manual_seed(0)
    model, losses = U.train(data, batch=4, lr=1e-2, base=8, max_steps=30, log=lambda *_: None)
    assert np.mean(losses[-5:]) < 0.8 * np.mean(losses[:5]), losses
    path = U.save_weights(model, tmp_path / "w.pt", {"base": 8, "input_size": [80, 60]})
    assert path.stat().st_size < 2_000_000
    loaded, cfg = U.load_weights(path)
    x = torch.from_numpy(data["x"][:2].astype(np.float32))
    with torch.no_grad():
        a, b = model(x), loaded(x)
    assert torch.allclose(a, b, atol=2e-2)  # fp16 storage
    seg = U.UNetSegmenter(weights=path)
    assert seg.input_size == (80, 60)
    with pytest.raises(SegmentationError, match="segmentation_data train"):
        U.load_weights(tmp_path / "missing.pt")
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(Exception):  # noqa: B017 (torch raises its own unpickling error)
        U.load_weights(tmp_path / "bad.pt")


def test_shipped_unet_weights_segment_the_room(scan):
    from tamma_lerobot.perception.segmentation import unet as U

    if not U.DEFAULT_WEIGHTS.is_file():
        pytest.skip(f"no shipped weights at {U.DEFAULT_WEIGHTS}")
    assert U.DEFAULT_WEIGHTS.stat().st_size < 2_000_000
    sim, views = scan
    seg = U.UNetSegmenter(threads=1)
    hits = n = 0
    for v in views[1::3]:
        res = seg.segment(v)
        gt = sim.view_segmentation(v)
        names = np.array(gt["label_names"])[gt["labels"]]
        for obj, spec in sim.object_specs.items():
            g = names == obj
            if g.sum() < 300:
                continue
            n += 1
            best = max(res.masks, key=lambda m: (m.mask & g).sum(), default=None)
            hits += int(
                best is not None
                and (best.mask & g).sum() / (best.mask | g).sum() >= 0.5
                and best.category == spec.category
            )
    assert n > 10 and hits / n >= 0.6, f"{hits}/{n}"


# ---- open vocabulary -----------------------------------------------------------------------------


def test_open_vocab_without_a_directory_names_what_is_missing(tmp_path, monkeypatch):
    from tamma_lerobot.perception.segmentation.open_vocab import OpenVocabSegmenter

    monkeypatch.delenv("TAMMA_OPEN_VOCAB_DIR", raising=False)
    with pytest.raises(SegmentationError, match="model_dir") as e:
        OpenVocabSegmenter()
    assert "\n" not in str(e.value)
    with pytest.raises(SegmentationError) as e:
        OpenVocabSegmenter(tmp_path / "nowhere")
    assert str(tmp_path / "nowhere") in str(e.value) and "\n" not in str(e.value)
    (tmp_path / "m" / "detector").mkdir(parents=True)
    with pytest.raises(SegmentationError) as e:
        OpenVocabSegmenter(tmp_path / "m")
    assert str(tmp_path / "m" / "sam") in str(e.value)
    (tmp_path / "m" / "sam").mkdir()
    with pytest.raises(SegmentationError) as e:  # empty directories: no transformers, or nothing to load
        OpenVocabSegmenter(tmp_path / "m")
    msg = str(e.value)
    assert ("open-vocab" in msg and "transformers" in msg) or "cannot load" in msg
    assert "\n" not in msg


def _tiny_open_vocab(root):
    """A randomly initialised GroundingDINO and SAM, a few kB each, saved like real checkpoints."""
    import torch
    from transformers import (
        BertConfig,
        BertTokenizerFast,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        GroundingDinoImageProcessor,
        GroundingDinoProcessor,
        SamConfig,
        SamImageProcessor,
        SamModel,
        SamProcessor,
        SwinConfig,
    )
    from transformers.models.sam.configuration_sam import (
        SamMaskDecoderConfig,
        SamPromptEncoderConfig,
        SamVisionConfig,
    )

    torch.manual_seed(0)
    words = [
        "[PAD]",
        "[UNK]",
        "[CLS]",
        "[SEP]",
        "[MASK]",
        ".",
        "cup",
        "mug",
        "bottle",
        "plate",
        "bowl",
        "basket",
        "pot",
        "cube",
        "sponge",
        "rubber",
        "duck",
        "toy",
        "car",
    ]
    det = root / "detector"
    det.mkdir(parents=True)
    (det / "vocab.txt").write_text("\n".join(words) + "\n")
    tok = BertTokenizerFast(vocab_file=str(det / "vocab.txt"))
    backbone = SwinConfig(
        embed_dim=8,
        depths=[1, 1],
        num_heads=[1, 1],
        window_size=4,
        image_size=64,
        out_features=["stage1", "stage2"],
    )
    text = BertConfig(
        vocab_size=len(words),
        hidden_size=16,
        num_hidden_layers=1,
        num_attention_heads=2,
        intermediate_size=32,
        max_position_embeddings=64,
    )
    cfg = GroundingDinoConfig(
        backbone_config=backbone,
        text_config=text,
        d_model=32,
        encoder_layers=1,
        decoder_layers=2,
        encoder_ffn_dim=32,
        decoder_ffn_dim=32,
        encoder_attention_heads=2,
        decoder_attention_heads=2,
        num_queries=10,
        num_feature_levels=2,
        encoder_n_points=2,
        decoder_n_points=2,
        max_text_len=64,
        use_timm_backbone=False,
        use_pretrained_backbone=False,
    )
    GroundingDinoForObjectDetection(cfg).save_pretrained(det)
    GroundingDinoProcessor(
        GroundingDinoImageProcessor(size={"shortest_edge": 64, "longest_edge": 96}), tok
    ).save_pretrained(det)
    sam = root / "sam"
    vc = SamVisionConfig(
        hidden_size=16,
        num_hidden_layers=1,
        num_attention_heads=2,
        mlp_dim=32,
        image_size=64,
        patch_size=16,
        output_channels=16,
        window_size=2,
        global_attn_indexes=[0],
        num_pos_feats=8,
    )
    pc = SamPromptEncoderConfig(hidden_size=16, image_size=64, patch_size=16, mask_input_channels=4)
    mc = SamMaskDecoderConfig(
        hidden_size=16, num_hidden_layers=1, num_attention_heads=2, mlp_dim=32, iou_head_hidden_dim=16
    )
    SamModel(SamConfig(vision_config=vc, prompt_encoder_config=pc, mask_decoder_config=mc)).save_pretrained(
        sam
    )
    SamProcessor(
        SamImageProcessor(size={"longest_edge": 64}, pad_size={"height": 64, "width": 64})
    ).save_pretrained(sam)


def test_open_vocab_loads_a_tiny_random_model_from_a_local_directory(tmp_path, scan):
    pytest.importorskip(
        "transformers",
        reason="transformers is not installed (the open-vocab extra): only the "
        "missing-directory error is tested",
    )
    from tamma_lerobot.perception.segmentation.open_vocab import OpenVocabSegmenter

    _tiny_open_vocab(tmp_path)
    seg = OpenVocabSegmenter(tmp_path, box_threshold=0.0, text_threshold=0.0)
    _, views = scan
    boxes = seg.detect(views[0].rgb)
    assert all(len(b) == 4 for b, _, _ in boxes)
    res = seg.segment(views[0])
    assert isinstance(res, ViewSegmentation) and res.backend == "open_vocab"
    for m in res.masks:  # random weights: whatever it finds must still be well-formed
        assert m.mask.shape == views[0].depth.shape and m.category in CATEGORIES


def test_achromatic_names_use_the_surface_orientation():
    """A grey top face in full light is as bright as a white side face (0.71 against 0.62 in the
    simulated room): the value alone names both the same; divided by the lighting a face of that
    orientation gets, they part."""
    from tamma_lerobot.perception.segmentation.classical import achromatic_name

    grey_top, white_side = np.full(200, 0.71), np.full(200, 0.62)
    assert achromatic_name(grey_top) == achromatic_name(white_side) == "white"  # no orientation: v90 rule
    assert achromatic_name(grey_top, np.full(200, 1.0)) == "grey"
    assert achromatic_name(white_side, np.full(200, 0.0)) == "white"
    # a face turned down (a bowl's bulge) is darker still, and still white
    assert achromatic_name(np.full(200, 0.42), np.full(200, -0.3)) == "white"
    assert achromatic_name(np.full(200, 0.42), np.full(200, 1.0)) == "grey"
    assert achromatic_name(np.full(200, 0.08), np.full(200, 0.0)) == "black"
    # the median decides: a black car's white cabin (a third of its pixels) leaves it black
    car = np.r_[np.full(140, 0.08), np.full(60, 1.0)]
    assert achromatic_name(car, np.full(200, 0.5)) == "black"
    # too few oriented pixels: the value rule
    nz = np.full(200, np.nan)
    nz[:20] = 1.0
    assert achromatic_name(grey_top, nz) == "white"


def test_view_normal_z_turns_normals_towards_the_camera():
    from tamma_lerobot.perception.segmentation.classical import view_normal_z

    P = np.zeros((2, 2, 3))
    n = np.zeros((2, 2, 3))
    n[..., 2] = [[1.0, -1.0], [0.6, -0.6]]  # the same faces with either sign
    ok = np.array([[True, True], [True, False]])
    nz = view_normal_z(P, n, ok, (0.0, 0.0, 1.0))  # the camera above
    assert np.allclose(nz[0], [1.0, 1.0]) and nz[1, 0] == pytest.approx(0.6) and np.isnan(nz[1, 1])
    assert np.allclose(view_normal_z(P, n, ok, (0.0, 0.0, -1.0))[0], [-1.0, -1.0])  # from below


def test_an_object_takes_its_sides_hue_where_its_sides_show():
    """A yellow sponge with a green scourer on top, seen from above: the top fills most of the view.
    Its sides are yellow; without orientations the top's green wins."""
    top, side = _px((30, 160, 55), 300), _px((240, 205, 25), 60)
    px = np.concatenate([top, side])
    nz = np.r_[np.full(300, 1.0), np.full(60, 0.1)]
    assert colour_name(colour_scores(px)) == "green"
    assert colour_name(colour_scores(px, nz)) == "yellow"
    assert colour_name(colour_scores(top, np.full(300, 1.0))) == "green"  # no sides: all pixels vote
    # too few side pixels (an edge's noisy normals): all pixels vote
    assert colour_name(colour_scores(np.concatenate([top, side[:10]]), np.r_[np.full(300, 1.0), np.full(10, 0.1)])) == "green"


def _arc(r_bottom, r_top, h, span_deg, noise_m, n=600, seed=0, hollow_top=True):
    """The near side of a round wall (radius r_bottom at the support to r_top at the rim), seen from
    one side: ``span_deg`` of it, with radial noise (D435-like depth error along the view) and the rim."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-math.radians(span_deg) / 2, math.radians(span_deg) / 2, n) - math.pi / 2
    z = rng.uniform(0, h, n)
    r = r_bottom + (r_top - r_bottom) * z / h + rng.normal(0, noise_m, n)
    return np.c_[r * np.cos(a), r * np.sin(a), z] + [1.0, 2.0, 0.75]


def test_a_noisy_arc_gives_its_circle_and_a_sloping_wall_its_rim():
    """A cup seen from one side under D435 noise is an arc of ~140 deg with 3.5 mm of radial noise:
    the algebraic circle fit shrinks it (23 mm for a 32 mm wall in dev room 300), the geometric one
    does not, and the arc is scored as the round body it is, not as the thin box its rectangle is (a
    toy robot). A bowl's sloping wall fits no single circle within the noise; a radius that changes
    with height does, and the footprint is its rim."""
    from tamma_lerobot.perception.segmentation.classical import _fit_circle, _refine_circle

    cup = _arc(0.032, 0.032, 0.09, 140, 0.0035)
    q = cup[:, :2]
    (kx, ky), kr = _fit_circle(q)
    (gx, gy), gr, k = _refine_circle(q, (kx, ky), kr)
    assert kr < 0.029 and abs(gr - 0.032) < 0.003 and math.hypot(gx - 1.0, gy - 2.0) < 0.003, (kr, gr)
    f = shape_features(cup, 0.75)
    assert f["width"] < 0.6 * f["length"] and abs(f["diameter"] - 0.064) < 0.006
    assert math.hypot(f["circle_x"] - 1.0, f["circle_y"] - 2.0) < 0.004
    assert f["hollow_circle"] > 0.9  # the inside of the circle is empty: the arc is a wall
    scores, _ = category_scores(f)
    assert max(scores, key=scores.get) == "cup", scores
    bowl = _arc(0.045, 0.075, 0.06, 150, 0.003, seed=1)
    f = shape_features(bowl, 0.75)
    assert abs(f["diameter"] - 0.15) < 0.012, f["diameter"]
    s = category_scores(f)[0]
    assert max(s, key=s.get) == "bowl", s
    # a toy robot's box, seen whole: a box, whatever circle its corners fit
    f = shape_features(_box(0.064, 0.03, 0.122), 0.75)
    s, kind = category_scores(f)
    assert max(s, key=s.get) == "toy" and kind == "robot", (s, kind)


def test_a_flat_block_is_a_cube_unless_its_top_is_a_scourer():
    """A test-split cuboid as flat as a sponge (7 x 6.5 x 3.5 cm, pink: no train cube or sponge is pink)
    is a cube when its top has its body's colour and a sponge when its top is a sponge's green scourer:
    the proportions alone call it a sponge. Without colours, the shape decides as before."""
    pts = _box(0.07, 0.065, 0.035, n=6000)
    pink, green = (235, 120, 200), (40, 170, 60)
    cols = np.tile(np.array(pink, np.uint8), (len(pts), 1))
    shape_only = category_scores(shape_features(pts, 0.75))[0]
    assert max(shape_only, key=shape_only.get) == "sponge"
    f = shape_features(pts, 0.75, cols)
    assert (f["top_colour"], f["body_colour"]) == ("pink", "pink")
    scores, _ = category_scores(f)
    assert max(scores, key=scores.get) == "cube", scores
    scourer = pts[:, 2] > pts[:, 2].max() - 0.007
    cols[scourer] = green
    f = shape_features(pts, 0.75, cols)
    assert (f["top_colour"], f["body_colour"]) == ("green", "pink")
    scores, _ = category_scores(f)
    assert max(scores, key=scores.get) == "sponge", scores
    # a toy car's white cabin on a red chassis is its own top colour; a car-sized red box is no car
    car = _car()
    ccol = np.tile(np.array((215, 30, 25), np.uint8), (len(car), 1))
    ccol[car[:, 2] > 0.75 + 0.029] = (240, 240, 240)
    scores, kind = category_scores(shape_features(car, 0.75, ccol))
    assert (max(scores, key=scores.get), kind) == ("toy", "car"), scores


def test_a_block_with_a_sparsely_seen_top_is_solid_and_a_cup_with_a_hidden_inside_hollow():
    """A 6.5 cm block seen on two sides with only 25 points on its top (a test-split cube in few scan
    views): the top's unseen cells are gaps between samples, not a hidden inside, so it is not hollow
    (the unseen cells once counted as hollow: 0.9, and it was named a cup). A cup whose inside the
    walls hide, seen as sparsely, stays hollow: nothing high stands in its middle."""
    rng = np.random.default_rng(0)
    e = 0.065
    p = _box(e, e, e, n=3000, rng=rng)
    top = p[:, 2] > p[:, 2].max() - 1e-6
    sides = p[~top]
    sides = sides[(sides[:, 0] <= sides[:, 0].min() + 1e-6) | (sides[:, 1] <= sides[:, 1].min() + 1e-6)]
    block = np.concatenate([sides[rng.choice(len(sides), 200, replace=False)],
                            p[top][rng.choice(top.sum(), 25, replace=False)]]) + rng.normal(0, 0.002, (225, 3))
    f = shape_features(block, 0.75)
    assert f["hollow"] < 0.1, f
    cup = _cylinder(0.036, 0.09, True, n=400, rng=rng)
    assert shape_features(cup, 0.75)["hollow_circle"] > 0.8


def _cast_boxes(T_map_cam, intr, boxes):
    """A depth (z) and colour image of axis-aligned boxes ``[(lo, hi, rgb), ...]`` seen by a pinhole
    camera (OpenCV axes), by slab intersection: the analytic truth a segmenter test needs."""
    W, H = int(intr.width), int(intr.height)
    u, v = np.meshgrid(np.arange(W) + 0.0, np.arange(H) + 0.0)
    d_cam = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1)
    R, o = T_map_cam[:3, :3], T_map_cam[:3, 3]
    d = d_cam @ R.T  # map-frame ray per pixel, scaled so that t is the z-depth
    t_best = np.full((H, W), np.inf)
    rgb = np.zeros((H, W, 3), np.uint8)
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, hi, colour in boxes:
            t0 = (np.asarray(lo) - o) / d
            t1 = (np.asarray(hi) - o) / d
            tn = np.nanmax(np.minimum(t0, t1), -1)
            tf = np.nanmin(np.maximum(t0, t1), -1)
            hit = (tn <= tf) & (tn > 0) & (tn < t_best)
            t_best[hit] = tn[hit]
            rgb[hit] = colour
    depth = np.where(np.isfinite(t_best), t_best, 0.0).astype(np.float32)
    return rgb, depth


def test_an_object_on_table_the_view_does_not_show_is_kept_and_a_chair_back_beside_it_is_not():
    """A view from the table's near edge: the image's lower edge cuts the table in front of a
    basket-sized block, and the block hides the table behind it, so almost none of the block stands
    over the table that the view shows (dev tidy-up room 503). The table beneath it is hidden from
    the view, so the block is an object on it; a chair's back beside the table, seen with the
    table's height at its own surface, is not."""
    from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics
    from tamma_lerobot.perception.segmentation.classical import largest_footprint_m
    from tamma_lerobot.perception.views import RGBDView
    from tamma_lerobot.robots.mobile_panda.wrist_camera import look_at

    intr = PinholeIntrinsics.from_fovy(42.6, 320, 240)
    top = 0.75
    table = ((0.0, 0.0, top - 0.04), (1.2, 0.7, top), (150, 110, 70))
    floor = ((-3.0, -3.0, -0.02), (3.0, 3.0, 0.0), (90, 90, 90))
    block = ((0.05, 0.03, top), (0.33, 0.25, top + 0.11), (235, 235, 235))
    chair = ((1.40, 0.25, 0.45), (1.44, 0.55, 0.92), (40, 40, 160))  # 20 cm off the table's edge
    T = look_at((0.19, -0.07, top + 0.28), (0.6, 0.35, top + 0.105))
    rgb, depth = _cast_boxes(T, intr, [table, floor, block, chair])
    view = RGBDView(rgb, depth, T, intr, "table_0")
    from tamma_lerobot.perception.segmentation.classical import lift_view

    pts, valid = lift_view(view)

    def on(box):
        (lo, hi, _) = box
        m = valid & np.all((pts >= np.asarray(lo) - 1e-4) & (pts <= np.asarray(hi) + 1e-4), -1)
        return m & (pts[..., 2] > top + 0.004)

    block_px, chair_px = on(block), on(chair)
    assert block_px.sum() > 3000 and chair_px.sum() > 50, (block_px.sum(), chair_px.sum())

    def best_iou(res, g):
        return max(((m.mask & g).sum() / (m.mask | g).sum() for m in res.masks), default=0.0)

    with_hidden = ClassicalSegmenter().segment(view)
    without = ClassicalSegmenter(hidden_support_m=0.0).segment(view)
    assert ClassicalSegmenter().hidden_support_m == largest_footprint_m() == pytest.approx(0.30)
    # only the table's far part is seen: the block's points stand beyond that footprint
    assert best_iou(without, block_px) < 0.3, best_iou(without, block_px)
    assert best_iou(with_hidden, block_px) > 0.9, best_iou(with_hidden, block_px)
    # the chair's back above the table's height: its foot at that height is its own surface, seen
    for res in (with_hidden, without):
        assert not any((m.mask & chair_px).sum() > 0.2 * m.mask.sum() for m in res.masks)


def test_a_short_arc_gives_no_circle():
    """A circle fitted to under 60 deg of arc runs off to flat, large circles: dev pour room 405's
    mug, fused from a 7 cm piece spanning 35 deg of a 22 cm circle, was named a pot twice its size.
    The points must span at least a 60 deg arc (chord >= radius) for the circle to count."""
    rng = np.random.default_rng(5)

    def arc(span_deg, r=0.045, n=500, noise=0.002):
        a = rng.uniform(-math.radians(span_deg) / 2, math.radians(span_deg) / 2, n)
        rr = r + rng.normal(0, noise, n)
        return np.c_[rr * np.cos(a), rr * np.sin(a), 0.75 + rng.uniform(0, 0.09, n)]

    assert shape_features(arc(120), 0.75)["diameter"] == pytest.approx(0.09, abs=0.012)
    short = shape_features(arc(35), 0.75)
    assert short["diameter"] == 0.0 and short["length"] < 0.03
