"""TaMMa's "imagine before you do it" (paper, section 3.3): estimate where an object will stand after
a placement by editing the 3D-Gaussian scene memory, and the render-and-compare baseline it is
compared with (paper, Table 1).

- ``placement_rule(task_kind, obj, dest, spec_obj, spec_dest)``: the placement a task intends, from the
  (believed) destination pose: into a container (plate, bowl, basket, pot, cup...) the object's
  bottom centre goes on the interior floor at the container's axis; on a non-container (a cube) on
  its top, centred; a cube on a cube with the yaw aligned (the 90-degree turn nearest the object's
  current yaw); ``"pour"``: the bottle tilted with its lip just above the cup's rim.
- ``imagine_placement(memory, world, task, iters=150, n_views=3)``: TaMMa's method, on a copy of the
  memory:

  1. the object's Gaussians are moved (``SceneMemory.insert_instance``, the paper's radius-0.1 m /
     100-neighbour outlier removal on the way) from where the world believes the object is to the rule
     pose in the destination subscene: its origin loses it, its destination gains it;
  2. the origin's hole is filled: ``n_views`` reference views of the origin subscene are rendered
     with the object gone; the pixels it covered are inpainted (colour: ``cv2.inpaint`` (Telea), a
     **classical stand-in for the paper's SDXL inpainting**; depth: the ray cast onto the object's
     support plane, where nothing else is seen in front of it, the paper's depth completion ``C``
     reduced to its plane case), unprojected into new Gaussians merged with the memory (concatenated,
     as the paper's "Gaussian merging"), and the origin subscene is fine-tuned on the inpainted
     images (``SceneMemory.finetune``: ``iters`` steps of 0.8 L1 + 0.2 D-SSIM);
  3. the destination subscene is fine-tuned on its reference views as rendered from the edited
     memory (``iters`` steps, the same loss). When origin and destination are the same subscene the
     inpainted images already show the object at its new place and one fine-tune serves both;
  4. the placement pose is **estimated from the edited memory**: the depth and instance maps rendered
     at the destination's reference views, the inserted instance's pixels back-projected and
     ``pose.estimate_pose`` run with the destination's support surface (the plate's / bowl's floor,
     the lower cube's top) as the plane.

  It returns the pose (``T_map_obj``: ready for the runner, lifted by the oracle's release clearance;
  ``T_rest``: the estimated resting pose), its deviation from the rule pose, the fine-tune rate in
  iterations per second (``its_per_s``, the paper's "Hz") and per-stage timings. Where the world's
  belief about the object's own pose is off, its Gaussians (which sit where the object really is
  relative to that belief) land off the rule pose by that error, and the estimate shows it.
- ``render_and_compare(memory, world, task, target_views, iters, init)``: the baseline. The object's
  Gaussians, inserted at ``init``, get a rigid pose (x, y, z, yaw) optimised with Adam through the
  differentiable rasteriser so that the renders of the memory with the object there match
  ``target_views`` (0.8 L1 + 0.2 D-SSIM on RGB; optionally a depth L1). Each step renders every target
  view (``views_per_step``): 4 degrees of freedom are poorly constrained by one view. It needs images
  of the scene *after* the placement, which a robot does not have before acting: the benchmark gives it
  the simulator's true "after" images, the baseline's best case. Its result is read out of the
  optimised scene with the same pose estimate as step 4 above (``estimate=True``), so that both methods
  report the same kind of measurement.

``ImaginationError`` (a ``ValueError``) names the cause and the fix for: an object or destination not
in the world or the memory, a destination subscene without views, an instance that the outlier
removal empties, a task kind that is not a placement, a pose that cannot be estimated.
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from tamma_lerobot.geometry.transforms import pose, rot_y, wrap_angle, yaw_of
from tamma_lerobot.objects.categories import category_template

STAND_INS = {
    "colour_inpainting": "cv2.inpaint (Telea) instead of the paper's SDXL inpainting model",
    "depth_completion": "ray cast onto the support plane (plane completion) instead of the paper's "
                        "diffusion depth completion",
    "object_insertion": "the object's own Gaussians moved rigidly (SceneMemory.insert_instance) instead of "
                        "SDXL-inpainting the object into 2-D views and unprojecting them",
}
RELEASE_CLEARANCE_M = {"inside": 0.012, "on": 0.006}  # the oracle's: 2 x / 1 x PLACE_CLEARANCE_M
PLACEMENT_KINDS = ("pick_place", "stack")
WINDOW_MARGIN = 0.05  # the edit window's margin, x the view's width (16 px at 320x240)


class ImaginationError(ValueError):
    """The placement cannot be imagined; the message names the cause and the fix."""


# ---- small geometry --------------------------------------------------------------------------------
_wrap, _yaw, _T, _ry = wrap_angle, yaw_of, pose, rot_y


def _pose_T(x) -> np.ndarray:
    T = np.asarray(x, float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ImaginationError(f"a pose must be a finite 4x4 T_map_obj, got shape {T.shape}")
    return T


def interior_floor(spec) -> float:
    """Height of a container's inner floor above its bottom face (its object frame), m."""
    it = spec.interior
    if it is None:
        raise ImaginationError(f"{spec.name!r} ({spec.category}) is not a container: it has no interior floor")
    return float(it.profile[0][0] if it.kind == "revolved" else it.dims[2])


def _spec(entry: dict):
    try:
        return category_template(entry["category"], entry.get("size"), measured=entry.get("measured"))
    except KeyError as err:
        raise ImaginationError(f"{entry.get('name')!r}: no template for category {entry.get('category')!r}") from err


def _check_entry(e, role: str) -> dict:
    if not isinstance(e, dict) or "T_map_obj" not in e or "category" not in e:
        raise ImaginationError(f"the {role} must be a world-object dict with 'T_map_obj', 'size' and 'category'")
    return e


# ---- the rule ------------------------------------------------------------------------------------
def placement_rule(task_kind: str, obj: dict, dest: dict, spec_obj=None, spec_dest=None, *, clearance_m: float = 0.0,
                   pour_tilt_rad: float = math.radians(100.0), pour_lip_above_rim_m: float = 0.02) -> np.ndarray:
    """``T_map_obj`` (bottom centre, z up) where the task means ``obj`` to end up, from the destination's
    pose ``dest["T_map_obj"]`` and size (world entries, estimated or true; ``spec_*``: the category
    shapes, ``objects.categories.category_template`` by default). ``clearance_m`` lifts the result (0: resting).

    - ``"pick_place"`` into a container (its spec has an ``interior``: plate, bowl, basket, pot, cup):
      bottom on the interior floor (scaled with the believed height), centred on the container's axis /
      box centre, the object's current yaw kept;
    - ``"pick_place"`` onto a non-container, and ``"stack"``: bottom on the top face, centred on the
      destination's body; a cube on a cube turned to the aligned yaw nearest its current one, anything
      else keeps its yaw;
    - ``"pour"``: the bottle tilted by ``pour_tilt_rad`` towards the cup, its lip ``pour_lip_above_rim_m``
      above the rim, half an inner radius in from the rim on the bottle's side (not upright: only the
      rule, ``imagine_placement`` does not estimate it)."""
    obj, dest = _check_entry(obj, "object"), _check_entry(dest, "destination")
    spec_obj = spec_obj if spec_obj is not None else _spec(obj)
    spec_dest = spec_dest if spec_dest is not None else _spec(dest)
    To, Td = _pose_T(obj["T_map_obj"]), _pose_T(dest["T_map_obj"])
    size_d = np.asarray(dest.get("size", spec_dest.size), float)
    yaw_rel = _wrap(_yaw(To) - _yaw(Td))
    if task_kind == "pour":
        size_o = np.asarray(obj.get("size", spec_obj.size), float)
        p = spec_dest.params
        r_in = float(p.get("outer_radius", size_d[1] / 2) - p.get("wall", 0.0)) * size_d[1] / spec_dest.size[1]
        u = To[:2, 3] - Td[:2, 3]
        u = u / np.linalg.norm(u) if np.linalg.norm(u) > 1e-6 else np.array([1.0, 0.0])
        lip = Td[:3, :3] @ [0.0, 0.0, size_d[2] + pour_lip_above_rim_m] + Td[:3, 3]
        lip[:2] += 0.5 * r_in * u
        R = _T(yaw=math.atan2(-u[1], -u[0])) @ _ry(pour_tilt_rad)
        R[:3, 3] = lip - R[:3, :3] @ [0.0, 0.0, size_o[2]]
        return R
    if task_kind not in PLACEMENT_KINDS:
        raise ImaginationError(f"task kind {task_kind!r} is not a placement: use 'pick_place', 'stack' or 'pour'")
    if task_kind == "pick_place" and spec_dest.interior is not None:
        floor = interior_floor(spec_dest) * size_d[2] / float(spec_dest.size[2])
        return Td @ _T(0.0, 0.0, floor + clearance_m, yaw_rel)
    if spec_obj.category == "cube" and spec_dest.category == "cube":
        yaw_rel = _wrap(round(yaw_rel / (math.pi / 2)) * (math.pi / 2))
    return Td @ _T(0.0, 0.0, float(size_d[2]) + clearance_m, yaw_rel)  # on the body's axis (a mug: not its handle)


def placement_mode(task_kind: str, spec_dest) -> str:
    """``"inside"`` (into a container) or ``"on"`` (on top), as ``placement_rule`` decides."""
    return "inside" if task_kind == "pick_place" and spec_dest.interior is not None else "on"


# ---- helpers on the memory -----------------------------------------------------------------------
def _objects(world) -> dict:
    objs = getattr(world, "objects", None)
    if objs is None and isinstance(world, dict):
        objs = world.get("objects")
    if not isinstance(objs, dict):
        raise ImaginationError("world has no objects: pass a policies.tamma.world.WorldModel (or a dict with 'objects')")
    return objs


def _resolve(memory, world, task) -> dict:
    if not isinstance(task, dict) or "kind" not in task:
        raise ImaginationError("task must be a dict {'kind': 'pick_place'|'stack', 'object': name, 'target': name}")
    objs = _objects(world)
    out = {"kind": task["kind"]}
    for role, key in (("object", "object"), ("destination", "target")):
        name = task.get(key)
        if name not in objs:
            raise ImaginationError(f"the task's {role} {name!r} is not in the world model (known: {sorted(objs)[:12]}"
                                   f"{'...' if len(objs) > 12 else ''}); build the world from the scan first")
        e = _check_entry(objs[name], role)
        iid = e.get("instance")
        if iid is None:
            raise ImaginationError(f"world object {name!r} has no 'instance': set it to the scene memory's instance id")
        if int(iid) not in memory.instance_ids():
            raise ImaginationError(f"the {role} {name!r} (instance {iid}) is not in the scene memory (it has "
                                   f"{len(memory.instance_ids())} instances): build the memory with the instance "
                                   "labels of the scan (SceneMemory.build(views, labels=...))")
        out[role] = e
        out[role + "_id"] = int(iid)
        out[role + "_name"] = name
    if out["object_id"] == out["destination_id"]:
        raise ImaginationError(f"object and destination are the same instance ({out['object_id']})")
    return out


def reference_views(memory, subscene: str, n_views: int = 3) -> list:
    """``n_views`` of the subscene's views, spread evenly over the scan order (around the table)."""
    views = memory.views_of(subscene)
    if not views:
        have = sorted({str(v.subscene) for v in memory.views})
        raise ImaginationError(f"subscene {subscene!r} has no views in the scene memory (views of {have}): scan it, "
                               "or load the memory with its scan's views (SceneMemory.load(path, views))")
    n = max(1, min(int(n_views), len(views)))
    return [views[int(round(i * len(views) / n)) % len(views)] for i in range(n)]


def _outlier_keep(points: np.ndarray, radius_m: float, min_neighbours: int) -> np.ndarray:
    from tamma_lerobot.perception.scene_memory import radius_outlier_mask

    k = min(int(min_neighbours), max(3, int(0.1 * len(points))))  # as SceneMemory.insert_instance
    return radius_outlier_mask(points, radius_m, k)


def _plane_of(T_support: np.ndarray) -> np.ndarray:
    n = T_support[:3, 2] / np.linalg.norm(T_support[:3, 2])
    return np.array([*n, -float(n @ T_support[:3, 3])])


def _plane_depth(intr, T_map_cam, plane) -> np.ndarray:
    """(H, W) camera z of the ray through each pixel hitting ``plane`` (0 where it does not, in front)."""
    H, W = int(intr.height), int(intr.width)
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1)  # z = 1
    T = np.asarray(T_map_cam, float)
    d_map = rays @ T[:3, :3].T
    n, off = np.asarray(plane[:3]), float(plane[3])
    denom = d_map @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -(n @ T[:3, 3] + off) / denom
    return np.where(np.isfinite(t) & (t > 0.05) & (t < 10.0), t, 0.0).astype(np.float32)


def _to_view(render: dict, v, subscene: str, name: str, depth=None):
    from tamma_lerobot.perception.views import RGBDView

    rgb = np.clip(np.round(render["rgb"] * 255.0), 0, 255).astype(np.uint8)
    d = render["depth_median"] if depth is None else depth
    return RGBDView(rgb, np.asarray(d, np.float32), np.asarray(v.T_map_cam, float), v.intrinsics, subscene,
                    {"name": name})


def _dilate(mask: np.ndarray, px: int) -> np.ndarray:
    import cv2

    if px <= 0:
        return mask
    return cv2.dilate(mask.astype(np.uint8), np.ones((2 * px + 1, 2 * px + 1), np.uint8)).astype(bool)


def _memory_from(memory, model):
    from tamma_lerobot.perception.scene_memory import SceneMemory

    return SceneMemory(model, memory.views, instance_names=dict(memory.instance_names), key=None,
                       meta={k: (dict(v) if isinstance(v, dict) else v) for k, v in memory.meta.items()})


def _fill_origin(mem, oid: int, pre: list[dict], views: list, subscene: str, plane: np.ndarray, *,
                 dilate_px: int = 2, inpaint_radius_px: int = 3, above_plane_m: float = 0.01,
                 fill_voxel_m: float = 0.005):
    """Inpaint the origin's hole in each reference view; returns (edited memory with the fill
    Gaussians merged, the inpainted target views, info, per view the edited pixels: the hole and
    where the object now shows)."""
    import cv2

    from tamma_lerobot.perception.gaussians import GaussianModel
    from tamma_lerobot.geometry.pointcloud import depth_to_points

    targets, fills, labels, edits, n_hole = [], [], [], [], 0
    support_ids: list[int] = []
    for k, (v, r0) in enumerate(zip(views, pre, strict=True)):
        r = mem.render(v.T_map_cam, v.intrinsics)
        was = _dilate(r0["instance"] == oid, dilate_px)
        hole = was & (r["instance"] != oid)  # (same subscene: the object may now stand in front)
        edits.append(was | (r["instance"] == oid))
        d_plane = _plane_depth(v.intrinsics, v.T_map_cam, plane)
        # what the memory shows behind the object: keep it where it is a real surface above the support
        dm = r["depth_median"]
        keep = np.zeros_like(hole)
        if hole.any():
            p, ok = depth_to_points(np.where(hole, dm, 0).astype(np.float32), v.intrinsics, depth_unit="m",
                                    T_base_cam=v.T_map_cam)
            h = p @ plane[:3] + plane[3]
            keep = (ok & (h > above_plane_m) & (r["alpha"].reshape(-1) > 0.9)).reshape(hole.shape) & hole
        fill = hole & ~keep & (d_plane > 0)
        n_hole += int(fill.sum())
        rgb = np.clip(np.round(r["rgb"] * 255.0), 0, 255).astype(np.uint8)
        if fill.any():
            rgb = cv2.inpaint(rgb, fill.astype(np.uint8), inpaint_radius_px, cv2.INPAINT_TELEA)
        depth = np.where(fill, d_plane, dm).astype(np.float32)
        tv = _to_view(r, v, subscene, f"{subscene}/inpainted{k}", depth)
        tv.rgb = rgb
        targets.append(tv)
        ring = _dilate(hole, 4) & ~hole
        ids = r["instance"][ring]
        support_ids += ids[(ids >= 0) & (ids != oid)].tolist()
        if fill.any():
            fills.append(_to_view(r, v, subscene, f"{subscene}/fill{k}", np.where(fill, d_plane, 0.0)))
            fills[-1].rgb = rgb
            labels.append(np.full(fill.shape, -1, np.int64))
    info = {"hole_pixels": n_hole, "fill_gaussians": 0, "support_instance": None}
    if not fills:
        return mem, targets, info, edits
    sup = int(np.bincount(support_ids).argmax()) if support_ids else -1
    info["support_instance"] = sup if sup >= 0 else None
    for lab in labels:
        lab[:] = sup
    model = mem.model
    # every pixel, 5 mm voxels: splats are composited at their centre's depth, so on a plane seen this
    # obliquely a 1-cm splat reads ~1 cm in front of it; smaller splats than the memory's 1-cm voxels keep
    # the fill no worse than the table around it (measured: both read ~1 cm high at 160x120, 53 deg)
    add = GaussianModel.from_views(fills, subsample=1, labels=labels, voxel_m=fill_voxel_m, init_opacity=0.7,
                                   subscene_names=model.subscene_names, device=model.device)
    if add.subscene_names != model.subscene_names:  # cannot happen: the fill views' subscene is the memory's
        raise ImaginationError(f"fill Gaussians got subscenes {add.subscene_names}, the memory has "
                               f"{model.subscene_names}")
    info["fill_gaussians"] = len(add)
    return _memory_from(mem, GaussianModel.concat([model, add])), targets, info, edits


def edit_window(mask: np.ndarray, margin_px: int, min_px: int = 24) -> tuple[int, int, int, int] | None:
    """The box ``(x0, y0, x1, y1)`` around ``mask``'s pixels grown by ``margin_px`` on each side (and to
    at least ``min_px`` per side, as far as the image allows), clipped to the image; None when the mask
    is empty."""
    ys, xs = np.nonzero(mask)
    if not len(xs):
        return None
    H, W = mask.shape
    box = []
    for lo, hi, n in ((xs.min(), xs.max() + 1, W), (ys.min(), ys.max() + 1, H)):
        lo, hi = int(lo) - margin_px, int(hi) + margin_px
        short = min(n, min_px) - (hi - lo)
        if short > 0:
            lo, hi = lo - short // 2, hi + short - short // 2
        lo, hi = max(0, lo - max(0, hi - n)), min(n, hi + max(0, -lo))  # slide back inside, then clip
        box.append((max(0, lo), min(n, hi)))
    (x0, x1), (y0, y1) = box
    return x0, y0, x1, y1


def _box_of(view) -> list[int]:
    """(x0, y0, x1, y1) of a fine-tune target in its full view (the whole image when not cropped)."""
    i = view.intrinsics
    return list(view.meta.get("window", (0, 0, int(i.width), int(i.height))))


def _windows(targets: list, edits: list, margin: float | None) -> list:
    """The fine-tune targets cut to the edited region of each view, grown by ``margin`` x the view's
    width (None: whole views); a view whose edit is empty is left out: fine-tuning on it could only
    blur what nothing changed."""
    if margin is None:
        return list(targets)
    out = []
    for t, m in zip(targets, edits, strict=True):
        box = edit_window(m, round(float(margin) * t.intrinsics.width))
        if box is not None and (t.depth[box[1]:box[3], box[0]:box[2]] > 0).any():
            out.append(t.crop(box))
    return out


def _estimate(mem, oid: int, views: list, category: str, plane: np.ndarray, yaw_ref: float, *,
              min_pixels: int = 10, seed: int = 0) -> tuple[np.ndarray, dict]:
    """Pose of instance ``oid`` from the memory's renders at ``views`` (depth median within its pixels)."""
    from tamma_lerobot.geometry.pointcloud import depth_to_points
    from tamma_lerobot.perception.pose import PoseError, estimate_pose
    from tamma_lerobot.perception.templates import get_template

    pts, n_pix = [], 0
    for v in views:
        r = mem.render(v.T_map_cam, v.intrinsics)
        m = (r["instance"] == oid) & (r["depth_median"] > 0)
        if m.sum() < min_pixels:
            continue
        n_pix += int(m.sum())
        p, ok = depth_to_points(np.where(m, r["depth_median"], 0.0).astype(np.float32), v.intrinsics,
                                depth_unit="m", T_base_cam=v.T_map_cam)
        pts.append(np.asarray(p)[np.asarray(ok)])
    if not pts:
        raise ImaginationError(f"the inserted instance {oid} is not visible (>= {min_pixels} px) in any reference "
                               "view of the destination: use more views (n_views) or check the rule pose")
    P = np.concatenate(pts)
    try:
        est = estimate_pose(P, category, plane=plane, seed=seed)
    except PoseError as err:
        raise ImaginationError(f"the placement pose cannot be estimated from the edited memory: {err}") from err
    T = np.asarray(est.T_map_obj, float).copy()
    sym = get_template(category).symmetry
    # symmetry-aware yaw: the equivalent yaw nearest the rule's (continuous symmetry: the rule's)
    yaw = yaw_ref if sym.period_rad == 0.0 else yaw_ref + _wrap_p(_yaw(T) - yaw_ref, sym.period_rad)
    R = _T(yaw=yaw)[:3, :3]
    n = plane[:3]
    if abs(n[2]) < 0.999:  # a tilted support: keep the estimate's up axis
        R = T[:3, :3] @ _T(yaw=yaw - _yaw(T))[:3, :3]
    T[:3, :3] = R
    return T, {"n_points": int(len(P)), "n_pixels": n_pix, "score": float(est.score), "rmse_m": float(est.rmse),
               "size": tuple(float(s) for s in est.size), "yaw_raw": float(est.yaw)}


def _wrap_p(a: float, p: float) -> float:
    return float((a + p / 2) % p - p / 2)


def pose_deviation(T_a, T_b, category: str | None = None) -> dict:
    """Translation distance (m) between two poses' origins and their yaw difference (rad, modulo the
    category's symmetry when given)."""
    from tamma_lerobot.perception.templates import get_template

    T_a, T_b = _pose_T(T_a), _pose_T(T_b)
    d = T_a[:3, 3] - T_b[:3, 3]
    dy = _wrap(_yaw(T_a) - _yaw(T_b))
    if category is not None:
        dy = get_template(category).symmetry.yaw_error(_yaw(T_a), _yaw(T_b))
    return {"translation_m": float(np.linalg.norm(d)), "xy_m": float(np.linalg.norm(d[:2])), "z_m": float(abs(d[2])),
            "yaw_rad": float(abs(dy))}


# ---- TaMMa's method ------------------------------------------------------------------------------
def imagine_placement(memory, world, task: dict, iters: int = 150, n_views: int = 3, method: str = "inpaint", *,
                      train_scale: float = 1.0, radius_m: float = 0.1, min_neighbours: int = 100,
                      target_views=None, keep_memory: bool = False, seed: int = 0,
                      window: float | None = None, **kw) -> dict:
    """Imagine ``task`` (``{"kind": "pick_place"|"stack", "object": name, "target": name}``, names of
    ``world.objects`` whose ``"instance"`` is the memory's instance id) by editing a copy of ``memory``
    and estimate the placement from the edited memory (module docstring). ``iters``: fine-tune
    iterations per edited subscene (paper: 150); ``n_views``: reference views per subscene (paper: 3);
    ``train_scale``: fine-tune resolution factor. ``window``: None fine-tunes on the whole reference
    views (the paper); a number, on the window around each view's edited pixels (the origin's hole
    and the object where it now shows) grown on each side by that fraction of the view's width
    (``WINDOW_MARGIN``): elsewhere the target is the memory's own render, which adds cost, not
    signal (``benchmarks/bench_imagine.py`` measures both). ``method="render_and_compare"`` runs the
    baseline instead (it needs ``target_views``: images of the scene after the placement).

    Returns ``T_map_obj`` (the estimated placement lifted by the oracle's release clearance: the goal
    for ``runner.placement_override``), ``T_rest`` (estimated resting pose), ``T_rule`` (the rule pose
    the object's Gaussians were inserted at), ``deviation`` (``T_rest`` vs ``T_rule``), ``its_per_s``
    (fine-tune iterations per second over all fine-tunes), ``timings`` (s), ``estimate`` (pose-fit
    details), ``origin`` / ``destination`` subscenes, ``fill`` (inpainting counts), ``stand_ins`` and,
    with ``keep_memory=True``, ``memory`` (the edited copy; ``memory`` itself is never modified)."""
    if method == "render_and_compare":
        if target_views is None:
            raise ImaginationError("method='render_and_compare' needs target_views: images of the scene after "
                                   "the placement")
        return render_and_compare(memory, world, task, target_views, iters, train_scale=train_scale, seed=seed, **kw)
    if method != "inpaint":
        raise ImaginationError(f"unknown method {method!r}: use 'inpaint' (TaMMa) or 'render_and_compare'")
    if kw:
        raise TypeError(f"imagine_placement() got unexpected arguments {sorted(kw)}")
    from tamma_lerobot.perception.scene_memory import SceneMemoryError

    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    r = _resolve(memory, world, task)
    if r["kind"] not in PLACEMENT_KINDS:
        raise ImaginationError(f"task kind {r['kind']!r}: imagination estimates upright placements (pick_place, "
                               "stack); a pour's tilted pose is only given by placement_rule(..., 'pour')")
    obj, dest, oid = r["object"], r["destination"], r["object_id"]
    spec_obj, spec_dest = _spec(obj), _spec(dest)
    origin = memory.subscene_of(oid)
    dsub = memory.subscene_of(r["destination_id"])
    dviews = reference_views(memory, dsub, n_views)
    try:
        oviews = reference_views(memory, origin, n_views)
    except ImaginationError:
        oviews = []  # no views of the origin: its hole is left as it is
    T_obj = _pose_T(obj["T_map_obj"])
    T_rule = placement_rule(r["kind"], obj, dest, spec_obj, spec_dest)
    mode = placement_mode(r["kind"], spec_dest)
    pts = memory.points_of_instance(oid)
    if not _outlier_keep(pts, radius_m, min_neighbours).any():
        raise ImaginationError(f"instance {r['object_name']!r}: every one of its {len(pts)} Gaussians fails the "
                               f"radius outlier test ({radius_m} m, {min_neighbours} neighbours): nothing to insert")
    fit_kw = {"train_scale": float(train_scale), "seed": int(seed)}

    # 1. move the object's Gaussians: removed at the origin, inserted at the rule pose
    t0 = time.perf_counter()
    pre = [memory.render(v.T_map_cam, v.intrinsics) for v in oviews]
    mem = memory.copy()
    try:
        mem.insert_instance(oid, T_rule @ np.linalg.inv(T_obj), dsub, radius_m=radius_m, min_neighbours=min_neighbours)
    except SceneMemoryError as err:
        raise ImaginationError(f"inserting {r['object_name']!r} at the destination failed: {err}") from err
    n_inserted = len(mem.points_of_instance(oid))
    timings["move"] = time.perf_counter() - t0

    # 2. the origin's hole: inpaint, merge, fine-tune
    t0 = time.perf_counter()
    fill = {"hole_pixels": 0, "fill_gaussians": 0, "support_instance": None}
    otargets, oedits = [], []
    if oviews:
        mem, otargets, fill, oedits = _fill_origin(mem, oid, pre, oviews, origin, _plane_of(T_obj))
    owin = _windows(otargets, oedits, window)
    timings["inpaint"] = time.perf_counter() - t0
    ft_its, ft_s, wins = 0, 0.0, {}
    if owin and iters > 0:
        t0 = time.perf_counter()
        wins[origin] = [_box_of(t) for t in owin]
        mem.finetune(origin, owin, iters=iters, **fit_kw)
        ft_its, ft_s = ft_its + mem.last_report.iters, ft_s + mem.last_report.seconds
        timings["finetune_origin"] = time.perf_counter() - t0

    # 3. the destination: fine-tune on its reference views as the edited memory renders them
    if dsub != origin or not otargets:
        t0 = time.perf_counter()
        renders = [mem.render(v.T_map_cam, v.intrinsics) for v in dviews]
        dtargets = [_to_view(r, v, dsub, f"{dsub}/edited{k}")
                    for k, (r, v) in enumerate(zip(renders, dviews, strict=True))]
        dwin = _windows(dtargets, [r["instance"] == oid for r in renders], window)
        timings["render_destination"] = time.perf_counter() - t0
        if iters > 0 and dwin:
            t0 = time.perf_counter()
            wins[dsub] = [_box_of(t) for t in dwin]
            mem.finetune(dsub, dwin, iters=iters, **fit_kw)
            ft_its, ft_s = ft_its + mem.last_report.iters, ft_s + mem.last_report.seconds
            timings["finetune_destination"] = time.perf_counter() - t0

    # 4. the placement, estimated from the edited memory
    t0 = time.perf_counter()
    plane = _plane_of(T_rule)
    T_rest, est = _estimate(mem, oid, dviews, obj["category"], plane, _yaw(T_rule), seed=seed)
    timings["estimate"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    T_out = T_rest.copy()
    T_out[:3, 3] += RELEASE_CLEARANCE_M[mode] * T_rest[:3, 2]
    return {"T_map_obj": T_out, "T_rest": T_rest, "T_rule": T_rule, "mode": mode,
            "deviation": pose_deviation(T_rest, T_rule, obj["category"]),
            "its_per_s": (ft_its / ft_s) if ft_s > 0 else float("nan"), "finetune_iters": ft_its,
            "window": window, "finetune_windows": wins,
            "timings": timings, "estimate": est, "origin": origin, "destination": dsub,
            "reference_views": [v.name for v in dviews], "n_inserted": n_inserted, "fill": fill,
            "method": "inpaint", "stand_ins": dict(STAND_INS), **({"memory": mem} if keep_memory else {})}


# ---- the baseline --------------------------------------------------------------------------------
def render_and_compare(memory, world, task: dict, target_views, iters: int = 150, init="rule", *,
                       views_per_step: int | None = None, train_scale: float = 1.0, lr_m: float = 2e-3,
                       lr_yaw: float = 2e-2, lr_final_ratio: float = 0.1, l1: float = 0.8, dssim: float = 0.2,
                       depth_weight: float = 0.0, radius_m: float = 0.1, min_neighbours: int = 100,
                       estimate: bool = True, seed: int = 0) -> dict:
    """The render-and-compare baseline: the object's Gaussians (outlier-filtered like an insertion),
    put at ``init`` (``"rule"``: the rule pose from ``world``; or a 4x4 ``T_map_obj``), are moved by a
    rigid (x, y, z, yaw) offset that Adam optimises through the rasteriser, each step rendering the
    whole memory (the object's original Gaussians removed) at ``views_per_step`` of ``target_views``
    (default all; a random subset otherwise) against those images with ``l1 * L1 + dssim * D-SSIM``
    (+ ``depth_weight`` x depth L1 where the target has depth). Learning rates decay exponentially to
    ``lr_final_ratio`` of ``lr_m`` (m) and ``lr_yaw`` (rad) over the run.

    The optimised pose ``T_opt`` is that of the object's *believed* frame (``world``'s ``T_map_obj``
    moved along with its Gaussians): where the belief is off, the Gaussians' geometry is off from it by
    the same error. ``estimate=True`` (default) therefore reads the placement out of the optimised scene
    as ``imagine_placement`` does (the memory with the Gaussians at ``T_opt``, rendered at the target
    views' poses, ``estimate_pose`` on the object's pixels with the support plane below ``T_opt``), so
    that both methods' poses are the same kind of measurement.

    Returns ``T_map_obj`` (the read-out pose; ``T_opt`` with ``estimate=False``), ``T_opt``, ``T_init``,
    ``T_rule``, ``its_per_s``, ``seconds`` (optimisation), ``iters``, ``losses``, ``history`` (``T_opt``
    every 10 steps), ``estimate`` (read-out details), ``total_s``."""
    from tamma_lerobot.perception.gaussians import photometric_loss, quat_multiply, rasterize, rotmat_to_quat
    from tamma_lerobot.perception.gaussians.losses import depth_l1
    from tamma_lerobot.perception.gaussians.model import PARAM_NAMES
    from tamma_lerobot.perception.gaussians.trainer import prepare_targets
    from tamma_lerobot.perception.scene_memory import RENDER_K_CAP, RENDER_TILE
    from tamma_lerobot.perception.views import ScanError, validate_views

    t_start = time.perf_counter()
    r = _resolve(memory, world, task)
    if r["kind"] not in PLACEMENT_KINDS:
        raise ImaginationError(f"task kind {r['kind']!r}: render-and-compare optimises upright placements "
                               "(pick_place, stack)")
    obj, dest, oid = r["object"], r["destination"], r["object_id"]
    try:
        target_views = validate_views(list(target_views or []))
    except ScanError as err:
        raise ImaginationError(f"target_views: {err}") from err
    T_obj = _pose_T(obj["T_map_obj"])
    T_rule = placement_rule(r["kind"], obj, dest, _spec(obj), _spec(dest))
    if isinstance(init, str) and init != "rule":
        raise ImaginationError(f"init={init!r}: pass 'rule' (the rule pose from the world) or a 4x4 T_map_obj")
    T_init = T_rule.copy() if init is None or isinstance(init, str) else _pose_T(init)
    model = memory.model
    mask = model.instance == oid
    objm, bg = model.subset(mask), model.subset(~mask)
    keep = _outlier_keep(objm.means.detach().cpu().numpy(), radius_m, min_neighbours)
    if not keep.any():
        raise ImaginationError(f"instance {r['object_name']!r}: every one of its {len(keep)} Gaussians fails the "
                               f"radius outlier test ({radius_m} m, {min_neighbours} neighbours): nothing to insert")
    objm = objm.subset(torch.as_tensor(keep, device=objm.device))
    dev = model.device
    D = T_init @ np.linalg.inv(T_obj)
    Rt = torch.as_tensor(D[:3, :3], dtype=torch.float32, device=dev)
    tt = torch.as_tensor(D[:3, 3], dtype=torch.float32, device=dev)
    with torch.no_grad():
        m0 = objm.means @ Rt.T + tt
        q0 = quat_multiply(rotmat_to_quat(Rt)[None].expand_as(objm.quats), objm.quats)
    o = torch.as_tensor(T_init[:3, 3], dtype=torch.float32, device=dev)
    bgp = [getattr(bg, k).detach() for k in PARAM_NAMES]
    rest = [getattr(objm, k).detach() for k in PARAM_NAMES[2:]]  # log_scales, opacity_logits, colors
    dt = torch.zeros(3, device=dev, requires_grad=True)
    dyaw = torch.zeros(1, device=dev, requires_grad=True)
    opt = torch.optim.Adam([{"params": [dt], "lr": lr_m}, {"params": [dyaw], "lr": lr_yaw}])
    targets = prepare_targets(target_views, float(train_scale), dev)
    n_step = len(targets) if views_per_step is None else max(1, min(int(views_per_step), len(targets)))
    rng = np.random.default_rng(seed)

    def pose_now() -> np.ndarray:
        a = float(dyaw.detach())
        T = T_init.copy()
        T[:3, :3] = _T(yaw=a)[:3, :3] @ T_init[:3, :3]
        T[:3, 3] = T_init[:3, 3] + dt.detach().cpu().numpy().astype(float)
        return T

    losses, history = [], [pose_now()]
    t0 = time.perf_counter()
    for step in range(int(iters)):
        frac = step / max(1, int(iters) - 1)
        for g, lr0 in zip(opt.param_groups, (lr_m, lr_yaw), strict=True):
            g["lr"] = lr0 * lr_final_ratio ** frac
        c, s = torch.cos(dyaw), torch.sin(dyaw)
        z, one = torch.zeros_like(c), torch.ones_like(c)
        Rz = torch.stack([torch.cat([c, -s, z]), torch.cat([s, c, z]), torch.cat([z, z, one])])
        means = (m0 - o) @ Rz.T + o + dt
        qz = torch.cat([torch.cos(dyaw / 2), z, z, torch.sin(dyaw / 2)])
        quats = quat_multiply(qz[None].expand_as(q0), q0)
        p = [torch.cat([bgp[0], means]), torch.cat([bgp[1], quats])]
        p += [torch.cat([b, x]) for b, x in zip(bgp[2:], rest, strict=True)]
        idx = range(len(targets)) if n_step == len(targets) else rng.choice(len(targets), n_step, replace=False)
        loss = 0.0
        for i in idx:
            t = targets[int(i)]
            out = rasterize(*p, t.T, t.intr, tile=RENDER_TILE, k_cap=RENDER_K_CAP)
            li = photometric_loss(out["rgb"], t.rgb, l1, dssim)
            if depth_weight:
                li = li + depth_weight * depth_l1(out["depth"], t.depth, t.valid & (out["alpha"].detach() > 0.1))
            loss = loss + li / n_step
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
        if (step + 1) % 10 == 0:
            history.append(pose_now())
    seconds = time.perf_counter() - t0
    T_fin = pose_now()
    T_out, est = T_fin, None
    if estimate:
        from tamma_lerobot.perception.scene_memory import SceneMemoryError

        mem = memory.copy()
        try:
            mem.insert_instance(oid, T_fin @ np.linalg.inv(T_obj), memory.subscene_of(r["destination_id"]),
                                radius_m=radius_m, min_neighbours=min_neighbours)
        except SceneMemoryError as err:
            raise ImaginationError(f"inserting {r['object_name']!r} at the optimised pose failed: {err}") from err
        T_out, est = _estimate(mem, oid, target_views, obj["category"], _plane_of(T_fin), _yaw(T_fin), seed=seed)
    return {"T_map_obj": T_out, "T_opt": T_fin, "T_init": T_init, "T_rule": T_rule, "iters": int(iters),
            "seconds": seconds, "its_per_s": (int(iters) / seconds) if seconds > 0 else float("nan"),
            "views_per_step": n_step, "losses": losses, "history": history, "estimate": est,
            "deviation_from_init": pose_deviation(T_fin, T_init), "total_s": time.perf_counter() - t_start,
            "method": "render_and_compare"}


__all__ = ["ImaginationError", "RELEASE_CLEARANCE_M", "STAND_INS", "imagine_placement", "interior_floor",
           "placement_mode", "placement_rule", "pose_deviation", "reference_views", "render_and_compare"]
