"""The scene memory on a simulated scan of the TaMMa room (seed 0, 160x120): coarse answers against
ground truth, refinement in a background thread, editing, caching and bad input."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch
from scipy.ndimage import binary_erosion

from tamma_lerobot.perception.gaussians import GaussianModel, GaussianModelError
from tamma_lerobot.geometry.pointcloud import depth_to_points
from tamma_lerobot.perception.scene_memory import FORMAT_VERSION, SceneMemory, SceneMemoryError
from tamma_lerobot.perception.views import RGBDView, ScanError


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def scan():
    from tamma_lerobot.sim.tamma_room import TammaRoomSim
    from tamma_lerobot.sim.tamma_room.scan import sim_scan

    sim = TammaRoomSim(seed=0, width=160, height=120)
    sim.reset(0)
    views = sim_scan(sim, n_views=20, room_views=3)
    labels = []
    for v in views:
        lab = sim.view_segmentation(v)["labels"].astype(np.int64)
        lab[lab == 0] = -1  # label 0 = nothing
        labels.append(lab)
    held = [v for v in views if v.subscene == "table_0"][2::5]  # 4 held-out views of table_0
    names = {v.name for v in held}
    keep = [i for i, v in enumerate(views) if v.name not in names]
    yield {"sim": sim, "views": [views[i] for i in keep], "labels": [labels[i] for i in keep], "held": held,
           "names": list(sim.label_names), "objects": sim.ground_truth_objects(),
           "tables": {t["name"]: t for t in sim.ground_truth_tables()}}
    sim.close()


@pytest.fixture(scope="module")
def memory(scan):
    return SceneMemory.build(scan["views"], scan["labels"], instance_names=scan["names"])


def top_down(table, height_m=0.9):
    """A camera above the table's centre looking straight down (x right = map +x, y down = map -y)."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [table["centre"][0], table["centre"][1], table["height"] + height_m]
    return T


def test_coarse_memory_answers_where_each_object_is(memory, scan):
    errs = []
    for o in scan["objects"]:
        i = scan["names"].index(o["name"])
        assert memory.subscene_of(i) == o["table"], o["name"]
        if len(memory.points_of_instance(i)) >= 30:
            errs.append(np.linalg.norm(memory.instance_centre(i) - o["centre"]))
    assert len(errs) >= 12
    # the worst is the duck: 36 Gaussians of the side the scan saw, its centre 17 mm from the truth's
    assert np.median(errs) < 0.005 and max(errs) < 0.02, errs
    assert memory.instance_id("red_cup") == scan["names"].index("red_cup")
    assert set(memory.subscenes) == {"table_0", "table_1", "table_2", "room"}


def test_rendered_table_top_depth_matches_the_table_height(memory, scan):
    sim = scan["sim"]
    intr = scan["views"][0].intrinsics
    for name in ("table_1", "table_2"):
        table = scan["tables"][name]
        T = top_down(table)
        out = memory.render(T, intr)
        gt = sim.segmentation(T)["labels"] == scan["names"].index(name)
        assert gt.sum() > 2000
        pts, ok = depth_to_points(out["depth"], intr, T_base_cam=T)
        ok = ok & gt.reshape(-1) & (out["alpha"].reshape(-1) > 0.5)
        assert ok.sum() > 0.9 * gt.sum()
        # the median depth is the table top; away from the table's edges and the objects on it (splats
        # blur across depth edges) nearly everywhere
        med, _ = depth_to_points(out["depth_median"], intr, T_base_cam=T)
        assert abs(np.median(med[ok, 2]) - table["height"]) < 0.002, (name, np.median(med[ok, 2]))
        inner = binary_erosion(gt, iterations=4).reshape(-1) & ok
        assert inner.sum() > 0.4 * gt.sum()
        assert np.mean(np.abs(med[inner, 2] - table["height"]) < 0.002) > 0.95
        # the expected depth reads a few mm deep: the coarse Gaussians let 0.1-1 % through to the floor
        assert abs(np.median(pts[ok, 2]) - table["height"]) < 0.006, (name, np.median(pts[ok, 2]))
        # the instance map says "table" where the simulator does
        assert (out["instance"][gt] == scan["names"].index(name)).mean() > 0.9


def test_background_refinement_improves_held_out_views_while_queries_keep_answering(scan):
    mem = SceneMemory.build(scan["views"], scan["labels"], instance_names=scan["names"])
    bottle = mem.instance_id("bottle")
    cup = mem.instance_id("red_cup")  # on table_1: untouched by refining table_0
    plate = mem.instance_id("plate")
    # table_1's Gaussians but the plate's (table_0's plate, which a view of table_1 saw too: the edit
    # below removes all of them)
    t1 = lambda: mem.model.subset((mem.model.subscene == mem.subscenes.index("table_1"))  # noqa: E731
                                  & (mem.model.instance != plate))
    before_t1 = t1()
    centre0 = mem.instance_centre(bottle)
    fut = mem.refine("table_0", 30, background=True, eval_views=scan["held"], train_scale=0.5)
    reads = 0
    while not fut.done() and reads < 10_000:
        c = mem.instance_centre(bottle)  # answered from the coarse memory meanwhile
        assert np.linalg.norm(c - centre0) < 0.02
        mem.points_of_instance(cup)
        reads += 1
        time.sleep(0.1)
    assert mem.refining in ([], ["table_0"])
    # an edit of the subscene being refined waits for the refinement instead of being overwritten
    n_removed = mem.remove_instance(plate)
    assert fut.done() and n_removed > 0
    report = fut.result()
    assert reads > 0
    assert report.iters == 30 and report.its_per_s > 0
    assert report.after["psnr"] > report.before["psnr"] + 1.0, (report.before, report.after)
    assert report.after["depth_mae_m"] < report.before["depth_mae_m"]
    assert plate not in mem.instance_ids()
    after_t1 = t1()
    for k in ("means", "colors", "opacity_logits", "instance"):
        assert torch.equal(getattr(before_t1, k), getattr(after_t1, k)), k  # other subscenes untouched
    assert mem.meta["refined_iters"] == {"table_0": 30}
    with pytest.raises(SceneMemoryError, match="unknown subscene"):
        mem.refine("table_9", 5)


def test_remove_and_insert_instance_edit_a_copy(memory, scan):
    mem = memory.copy()
    cup = mem.instance_id("red_cup")
    table = scan["tables"]["table_1"]
    T = top_down(table)
    intr = scan["views"][0].intrinsics
    before = mem.render(T, intr)
    was = before["instance"] == cup
    assert was.sum() > 30
    n = mem.remove_instance(cup)
    assert n == len(memory.points_of_instance(cup))
    after = mem.render(T, intr)
    assert not (after["instance"] == cup).any()
    assert np.median(after["depth"][was]) > np.median(before["depth"][was]) + 0.02  # now the table top behind it
    assert cup in memory.instance_ids()  # the original is untouched
    with pytest.raises(SceneMemoryError, match="not in the scene memory"):
        mem.points_of_instance(cup)

    # move the cup on its table: a rotation about its vertical axis and a shift
    mem = memory.copy()
    c0 = mem.instance_centre(cup)
    yaw = 0.7
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    shift = np.array([0.12, -0.05, 0.0])
    D = np.eye(4)
    D[:3, :3] = R
    D[:3, 3] = c0 + shift - R @ c0
    p0 = mem.points_of_instance(cup)
    assert mem.insert_instance(cup, D) == cup
    p1 = mem.points_of_instance(cup)
    assert len(p1) <= len(p0) and len(p1) > 0.9 * len(p0)  # radius outlier removal drops a few at most
    moved = p0 @ R.T + D[:3, 3]
    d = np.linalg.norm(p1[:, None] - moved[None], axis=-1).min(1)
    assert d.max() < 1e-5  # every kept Gaussian is a rigidly moved original
    assert np.linalg.norm(mem.points_of_instance(cup).mean(0) - (p0.mean(0) @ R.T + D[:3, 3])) < 0.01
    assert mem.subscene_of(cup) == "table_1"
    out = mem.render(T, intr)
    u = intr.fx * (c0 + shift - T[:3, 3]) @ T[:3, 0] / ((c0 + shift - T[:3, 3]) @ T[:3, 2]) + intr.cx
    v = intr.fy * (c0 + shift - T[:3, 3]) @ T[:3, 1] / ((c0 + shift - T[:3, 3]) @ T[:3, 2]) + intr.cy
    # seen from above the cup is a ring around its new centre (the scan saw little of its inside)
    vv, uu = np.nonzero(out["instance"] == cup)
    assert len(uu) > 30 and np.hypot(uu.mean() - u, vv.mean() - v) < 2.0, (uu.mean(), vv.mean(), u, v)

    # copy the cup onto table_2: a new instance, the original stays
    t2 = scan["tables"]["table_2"]
    D = np.eye(4)
    D[:3, 3] = [t2["centre"][0] - c0[0], t2["centre"][1] - c0[1], t2["height"] - table["height"]]
    new = mem.insert_instance(cup, D, copy=True)
    assert new != cup and {new, cup} <= set(mem.instance_ids())
    assert mem.subscene_of(new) == "table_2"
    assert mem.instance_names[new] == "red_cup_copy"
    with pytest.raises(SceneMemoryError, match="rigid"):
        mem.insert_instance(cup, np.diag([2.0, 1, 1, 1]))


def test_finetune_returns_its_rate_and_only_touches_its_subscene(memory, scan):
    mem = memory.copy()
    views = mem.views_of("table_2")[:3]
    t0 = mem.model.subset(mem.model.subscene == mem.subscenes.index("table_0"))
    rate = mem.finetune("table_2", views, iters=8, train_scale=0.5)
    assert rate > 0 and mem.last_report.iters == 8 and np.isfinite(mem.last_report.losses).all()
    t0b = mem.model.subset(mem.model.subscene == mem.subscenes.index("table_0"))
    assert torch.equal(t0.means, t0b.means)
    r = mem.refine("table_2", 2, holdout_every=5, train_scale=0.5)  # every 5th of its 20 views held out
    assert r.iters == 2 and r.before["n_views"] == r.after["n_views"] == 4
    fut = mem.refine("table_1", 10_000, background=True, train_scale=0.5)
    mem.stop_refining()  # stops at the next step and publishes what it has
    assert fut.result().iters < 10_000 and mem.refining == []


def test_a_culled_fine_tune_equals_one_that_renders_everything(memory):
    """Fine-tuning on a window of a view: the Gaussians that reach no view are left out of the
    render (``fit(cull=True)``); the result is the same as rendering the whole memory every step."""
    from tamma_lerobot.perception.gaussians.trainer import fit

    mem = memory
    sidx = mem.subscenes.index("table_2")
    m = mem.model
    v = mem.views_of("table_2")[0]
    W, H = v.intrinsics.width, v.intrinsics.height
    win = [v.crop((W // 4, H // 4, W // 2, H // 2))]
    out = []
    for cull in (False, True):
        sub, frozen = m.subset(m.subscene == sidx), m.subset(m.subscene != sidx)
        rep = fit(sub, win, 6, frozen=frozen, strategy=None, depth_weight=0.0, cull=cull, tile=8)
        out.append((sub, rep))
    (a, ra), (b, rb) = out
    assert ra.n_rendered is None and rb.n_rendered < 0.5 * len(m), rb.n_rendered
    assert len(b) == len(a) and np.allclose(ra.losses, rb.losses, rtol=1e-4)
    for k, x in a.tensors().items():
        assert torch.allclose(x, b.tensors()[k], atol=1e-5), k
    assert not torch.equal(a.means, m.subset(m.subscene == sidx).means)  # it did train


def test_save_load_round_trip_is_bit_exact_and_the_cache_hits(scan, tmp_path, monkeypatch):
    views, labels = scan["views"], scan["labels"]
    mem = SceneMemory.build_or_load(views, tmp_path, labels, instance_names=scan["names"])
    assert not mem.from_cache and mem.cache_path.exists()

    def no_build(*a, **k):
        raise AssertionError("the cache should have answered")

    monkeypatch.setattr(GaussianModel, "from_views", no_build)
    again = SceneMemory.build_or_load(views, tmp_path, labels)
    assert again.from_cache and again.key == mem.key
    for k, a in mem.model.tensors().items():
        b = again.model.tensors()[k]
        assert a.dtype == b.dtype and torch.equal(a, b), k
    assert again.model.subscene_names == mem.model.subscene_names
    assert again.instance_names == mem.instance_names
    assert again.views_of("table_1")  # views re-attached for refinement
    monkeypatch.undo()

    # another scan (one pixel differs) misses the cache
    other = [RGBDView(v.rgb.copy(), v.depth, v.T_map_cam, v.intrinsics, v.subscene, v.meta) for v in views]
    other[0].rgb[0, 0] ^= 1
    miss = SceneMemory.build_or_load(other, tmp_path, labels)
    assert not miss.from_cache and miss.cache_path != mem.cache_path

    # a file of another format version is refused with the fix
    blob = torch.load(mem.cache_path, weights_only=True)
    blob["version"] = FORMAT_VERSION + 1
    torch.save(blob, tmp_path / "old.pt")
    with pytest.raises(SceneMemoryError, match="version .* delete the file and rebuild"):
        SceneMemory.load(tmp_path / "old.pt")
    loaded = SceneMemory.load(mem.cache_path)  # without views: answers queries, cannot refine
    assert loaded.instance_ids() == mem.instance_ids()
    with pytest.raises(SceneMemoryError, match="has no views"):
        loaded.refine("table_0", 5)


def test_bad_input_gives_one_line_errors(scan):
    v = scan["views"][0]
    no_pose = RGBDView(v.rgb, v.depth, None, v.intrinsics, v.subscene, {"name": "t0/x"})
    with pytest.raises(ScanError, match="camera pose missing"):
        SceneMemory.build([no_pose])
    dark = RGBDView(v.rgb, np.zeros_like(v.depth), v.T_map_cam, v.intrinsics, v.subscene, {"name": "t0/y"})
    with pytest.raises(ScanError, match="depth is all zero"):
        SceneMemory.build([v, dark])
    with pytest.raises(ScanError, match="no views"):
        SceneMemory.build([])
    with pytest.raises(GaussianModelError, match="shape"):
        SceneMemory.build([v], [np.zeros((3, 3), int)])
    mem = SceneMemory.build([v])
    with pytest.raises(SceneMemoryError, match="instance 5 is not in the scene memory"):
        mem.instance_centre(5)
    for err in (ScanError, GaussianModelError, SceneMemoryError):
        assert issubclass(err, ValueError)
