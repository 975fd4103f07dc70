"""TaMMa's perception for one episode: scan -> scene memory + semantics -> coarse world -> refined
poses -> imagined placement. Nothing here reads the simulator.

- ``load_scan``: segment every scan view (``policy.segmenter``), complete the depth of the objects the
  camera returned none on (glass: the classical segmenter's depth-hole masks, ``policy.depth_completion``)
  and fuse the masks into instances (``perception.semantics``); build or load the scene memory of the scan with those instance ids on
  its Gaussians (``perception.scene_memory``, cached under ``policy.cache_dir`` by the scan's
  content); table tops from each subscene's points (``perception.tables``).
- ``coarse_world``: the instruction's phrases resolved to instances (``perception.query``); every
  instance becomes a world object with its category template's size, standing at its fused centre on
  its table (the coarse pose: no yaw beyond the instance's footprint axis).
- ``refine``: the subscenes the task touches are completed (``policy.depth_completion`` on every scan
  view, mask-guided per instance) and refined (Gaussian optimisation on the completed views); then,
  per object of the task, the completed depth of that subscene's views within the instance's masks
  (holes filled from the refined memory's rendered depth; ``policy.pose_source="memory"``: the
  rendered depth only) is fused into one cloud and the category-level pose and size are estimated
  from it (``perception.pose``, support plane = the table top).
- ``imagine``: see ``perception.imagine``.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from tamma_lerobot.geometry.transforms import pose as _T
from tamma_lerobot.vocabulary import CATEGORIES as TEMPLATE_CATEGORIES
from tamma_lerobot.vocabulary import SMALL_CATEGORIES as SMALL

from .errors import NotInScan, TaskAborted
from .world import WorldModel, template_spec

logger = logging.getLogger(__name__)
SEMANTICS_VERSION = 20  # bump when segmentation or fusion changes: cached semantics are rebuilt


# A walled container's template fit either locks (score >= 0.94 and <= 0.8 cm from the truth over
# bench_tamma's 45 rooms) or slides a wall's width (3-10 cm at scores <= 0.67, one of them only 3.0
# cm from its coarse centre: long room 100's basket, where the bottle then came down on the rim),
# while its coarse centre, the middle of many wall points, was within 0.3 cm of the truth
WALLED = ("basket", "pot")
WALLED_MAX_SHIFT_M, WALLED_MIN_SCORE = 0.01, 0.9


def trust_fine_pose(coarse_centre, fine_centre, score: float, max_shift_m: float = 0.03,
                    min_score: float = 0.6, category: str | None = None) -> bool:
    """Whether a fine (refined) pose replaces the coarse one: it stays within ``max_shift_m`` of the
    coarse centre in the table plane, or its template fit is good (``score >= min_score``). A fine
    pose that moved far with a poor fit has most likely matched the template to the wrong surface.
    For a walled container (``WALLED``) the bounds tighten to ``WALLED_MAX_SHIFT_M`` and
    ``WALLED_MIN_SCORE``."""
    if category in WALLED:
        max_shift_m, min_score = min(max_shift_m, WALLED_MAX_SHIFT_M), max(min_score, WALLED_MIN_SCORE)
    shift = float(np.linalg.norm(np.asarray(fine_centre, float)[:2] - np.asarray(coarse_centre, float)[:2]))
    return shift <= max_shift_m or float(score) >= min_score


def _peak_rss_mb() -> float | None:
    """The process's peak resident set size (MB; None where the platform does not say)."""
    try:
        import resource
        import sys

        kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return round(kb / (2**20 if sys.platform == "darwin" else 2**10), 1)  # bytes on macOS, kB on Linux
    except (ImportError, OSError):
        return None


def _obj_name(inst) -> str:
    return f"{inst.description.replace(' ', '_')}#{inst.id}"


# The semantics cache is arrays + JSON in one .npz, read with allow_pickle=False: whoever can write the
# cache directory can change the numbers the policy sees, never run code in it (a pickle would let them).
SEMANTICS_FORMAT = "tamma_semantics"
_INSTANCE_ARRAYS = ("centre", "points", "extent", "point_colours")
_INSTANCE_VALUES = ("id", "category", "colour", "subscene", "n_views", "kind", "yaw", "support_height",
                    "views")


def _plain(value, where: str):
    """``value`` as JSON types (numpy scalars become Python ones); anything else is refused, so that what
    loads is what was saved (a tuple would come back a list)."""
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise TypeError(f"{where}: only string keys can be cached")
        return {k: _plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v, f"{where}[]") for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"{where}: a {type(value).__name__} cannot be cached as JSON")


def save_semantics(path: str | Path, semantics) -> Path:
    """Write a ``SceneSemantics`` without per-view segmentations (``build_semantics(...,
    keep_segmentations=False)``, what :meth:`Perception.load_scan` builds) to ``path`` (.npz)."""
    if semantics.segmentations:
        raise ValueError("the semantics cache holds no per-view segmentations: build them with "
                         "keep_segmentations=False")
    arrays: dict[str, np.ndarray] = {}

    def put(name: str, a) -> str:
        arrays[name] = np.asarray(a)
        return name

    def instance(prefix: str, inst) -> dict:
        d = {f: _plain(getattr(inst, f), f"{prefix}.{f}") for f in _INSTANCE_VALUES}
        d["scores"] = _plain(inst.scores, f"{prefix}.scores")
        for f in _INSTANCE_ARRAYS:
            a = getattr(inst, f)
            d[f] = None if a is None else put(f"{prefix}.{f}", a)
        return d

    subscenes = {name: {**sub, "centre": None if sub.get("centre") is None else list(sub["centre"])}
                 for name, sub in semantics.subscenes.items()}  # JSON has no tuples: load makes it one again
    header = {
        "format": SEMANTICS_FORMAT,
        "version": SEMANTICS_VERSION,
        "instances": [instance(f"instances.{i}", x) for i, x in enumerate(semantics.instances)],
        "tentative": [instance(f"tentative.{i}", x) for i, x in enumerate(semantics.tentative)],
        "instance_images": [put(f"instance_images.{i}", image)
                            for i, image in enumerate(semantics.instance_images)],
        "subscenes": _plain(subscenes, "subscenes"),
        "depth_fills": [[int(vi), put(f"depth_fills.{i}.idx", idx), put(f"depth_fills.{i}.m", m)]
                        for i, (vi, idx, m) in enumerate(semantics.depth_fills)],
        "registration": _plain(getattr(semantics, "registration", {}) or {}, "registration"),
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, header=np.array(json.dumps(header)), **arrays)
    os.replace(tmp, path)  # a reader never sees half a file
    return path


def load_semantics(path: str | Path):
    """The ``SceneSemantics`` :func:`save_semantics` wrote, or None when ``path`` is missing, unreadable,
    or of another format or version (the caller rebuilds it)."""
    from tamma_lerobot.perception.semantics import ObjectInstance, SceneSemantics

    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        header = json.loads(str(arrays.pop("header")))
        if header.get("format") != SEMANTICS_FORMAT or header.get("version") != SEMANTICS_VERSION:
            return None

        def instance(d: dict):
            return ObjectInstance(**{f: d[f] for f in _INSTANCE_VALUES}, scores=d["scores"],
                                  **{f: None if d[f] is None else arrays[d[f]] for f in _INSTANCE_ARRAYS})

        subscenes = {name: {**sub, "centre": None if sub.get("centre") is None else tuple(sub["centre"])}
                     for name, sub in header["subscenes"].items()}
        return SceneSemantics(
            instances=[instance(d) for d in header["instances"]],
            instance_images=[arrays[name] for name in header["instance_images"]],
            segmentations=[],
            subscenes=subscenes,
            depth_fills=[(vi, arrays[idx], arrays[m]) for vi, idx, m in header["depth_fills"]],
            tentative=[instance(d) for d in header["tentative"]],
            registration=header.get("registration", {}),
        )
    except (OSError, ValueError, KeyError, TypeError) as err:  # json and zip errors are ValueErrors/OSErrors
        logger.info("ignoring the semantics cache %s (%s): rebuilding it", path, err)
        return None


class Perception:
    def __init__(self, cfg, timer=None):
        self.cfg = cfg
        self.timer = timer
        self.views = []
        self.semantics = None
        self.memory = None
        self.tables: dict = {}
        self.names: dict[int, str] = {}
        self.report: dict = {}
        self._refined: set[str] = set()
        self._table_points: dict[str, np.ndarray] = {}  # each table's scan points (half resolution)

    # ---- scan -> memory -----------------------------------------------------------------------
    def load_scan(self, scan) -> None:
        from tamma_lerobot.geometry.pointcloud import depth_to_points
        from tamma_lerobot.perception.scene_memory import SceneMemory, views_key
        from tamma_lerobot.perception.semantics import apply_depth_fills, apply_registration, build_semantics
        from tamma_lerobot.perception.tables import estimate_table
        from tamma_lerobot.perception.views import validate_views, views_from_dataset

        if isinstance(scan, dict):
            views = scan.get("views") or []
        else:
            views = views_from_dataset(scan)
        if not views and self.cfg.scan_root:
            views = views_from_dataset(self.cfg.scan_root)
        # copies: registration corrects their camera poses, and the scan's own views stay as recorded
        self.views = validate_views([copy.copy(v) for v in views])
        # the scan's size (what a recording of it holds): views, pixels, megabytes of colour and depth
        self.report["scan"] = {"views": len(self.views), "pixels": int(sum(v.depth.size for v in self.views)),
                               "mb": round(sum(v.rgb.nbytes + v.depth.nbytes for v in self.views) / 2**20, 1)}
        t_scan = time.perf_counter()
        cache = Path(self.cfg.cache_dir).expanduser()
        cache.mkdir(parents=True, exist_ok=True)
        spread = float(self.cfg.station_spread_m)
        key = views_key(self.views, None, {"segmenter": self.cfg.segmenter, "weights": self.cfg.segmenter_weights,
                                           "completion": self.cfg.depth_completion, "version": SEMANTICS_VERSION,
                                           **({"station_spread_m": round(spread, 4)} if spread > 0 else {})})
        # .npz (arrays + JSON); an older cache's semantics_<key>.pkl is never read
        sem_path = cache / f"semantics_{key[:20]}.npz"
        self.semantics = load_semantics(sem_path) if sem_path.exists() else None
        if self.semantics is not None:
            apply_depth_fills(self.views, getattr(self.semantics, "depth_fills", []))
            apply_registration(self.views, getattr(self.semantics, "registration", {}))
            self.report["semantics_cached"] = True
        else:
            seg = self._segmenter()
            hole_completer = self._hole_completer()
            sigma = (float(self.cfg.base_sigma_m), float(self.cfg.base_sigma_deg))
            self.semantics = build_semantics(self.views, seg, completer=hole_completer, keep_segmentations=False,
                                             base_sigma=sigma if spread > 0 else None, station_spread_m=spread)
            save_semantics(sem_path, self.semantics)
            self.report["semantics_cached"] = False
        self.report["depth_hole_fills"] = len(getattr(self.semantics, "depth_fills", []))
        reg = getattr(self.semantics, "registration", {}) or {}
        self.report["registration"] = {k: v for k, v in reg.items() if k not in ("corrections_T", "corrections")}
        seen = [*self.semantics.instances, *getattr(self.semantics, "tentative", [])]
        self.names = {i.id: _obj_name(i) for i in seen}
        t_sem = time.perf_counter()
        self.memory = SceneMemory.build_or_load(self.views, cache, labels=self.semantics.instance_images,
                                                instance_names=self.names)
        self.report["memory_cached"] = bool(self.memory.from_cache)
        self.report["n_gaussians"] = int(self.memory.n_gaussians)
        # wall seconds of the semantics (segmentation, completion, registration, fusion) and of the
        # Gaussian memory, each 0-ish when cached; the process's peak resident memory so far
        self.report["build_s"] = {"semantics": round(t_sem - t_scan, 2), "memory": round(time.perf_counter() - t_sem, 2)}
        self.report["peak_rss_mb"] = _peak_rss_mb()
        for sub in sorted({v.subscene for v in self.views if v.subscene and v.subscene != "room"}):
            pts = []
            for v in self.views:
                if v.subscene == sub:
                    p, ok = depth_to_points(v.depth[::2, ::2].copy(), _half(v.intrinsics), depth_unit="m",
                                            T_base_cam=v.T_map_cam)
                    pts.append(np.asarray(p)[np.asarray(ok)])
            aim = self.semantics.subscenes.get(sub, {}).get("centre")
            self._table_points[sub] = np.concatenate(pts)
            self.tables[sub] = estimate_table(self._table_points[sub], sub, near_xy=None if aim is None else aim[:2])

    def _segmenter(self):
        from tamma_lerobot.perception.segmentation.factory import get_segmenter

        kw = {}
        if self.cfg.segmenter in ("unet", "open_vocab") and self.cfg.segmenter_weights:
            kw["weights" if self.cfg.segmenter == "unet" else "model_dir"] = self.cfg.segmenter_weights
        return get_segmenter(self.cfg.segmenter, **kw)

    # ---- coarse -----------------------------------------------------------------------------------
    def _object(self, inst) -> dict:
        kind = inst.kind if inst.category == "toy" else None  # a toy's kind (duck, car, robot) as perceived
        spec = template_spec(inst.category, inst.extent, kind=kind)
        table = self.tables.get(inst.subscene)
        z = float(table["height"]) if table is not None else float(inst.support_height or inst.centre[2] - spec.size[2] / 2)
        T = _T(float(inst.centre[0]), float(inst.centre[1]), z, float(inst.yaw))
        return {"name": self.names[inst.id], "instance": inst.id, "category": inst.category, "colour": inst.colour,
                "size": tuple(float(s) for s in spec.size), "T_map_obj": T,
                "centre": (T @ np.r_[0.0, 0.0, spec.size[2] / 2, 1.0])[:3], "table": inst.subscene,
                "surface": "top", "estimated": "coarse", **({"kind": kind} if kind else {})}

    def _confirmed_objects(self) -> dict:
        return {self.names[i.id]: self._object(i) for i in self.semantics.instances
                if i.subscene in self.tables and i.category in TEMPLATE_CATEGORIES}

    def scene_world(self, base_map) -> WorldModel:
        """What the robot believes before any task: every confirmed instance on a table, the tables,
        the base map and the scan's points (what a search drives and aims the arm in)."""
        return WorldModel(objects=self._confirmed_objects(), tables=dict(self.tables), base_map=base_map,
                          points=self._scan_points())

    def coarse_world(self, task_words: dict, base_map, viewpoint=None) -> tuple[WorldModel, dict]:
        """The world and the task the instruction names, from the scene's instances (the query).
        Raises ``NotInScan`` when the query finds nothing it names (a search may), ``TaskAborted``
        for every other reason the query gives."""
        from tamma_lerobot.perception.query import QueryError, UnknownObjectError, VocabularyError, resolve_instruction

        try:
            r = resolve_instruction(task_words, self.semantics, viewpoint)
        except VocabularyError as err:  # a word the policy does not know: no search finds it
            raise TaskAborted(str(err)) from err
        except UnknownObjectError as err:
            raise NotInScan(str(err), err.query) from err
        except QueryError as err:
            raise TaskAborted(str(err)) from err
        objs = self._confirmed_objects()
        # an object seen in one scan view only enters the world when the task needs it (named, or
        # on the table to tidy up): a stray one-view blob elsewhere stays out, as an unseen object would
        steps = r.get("steps", [r])
        wanted = {id(x.instance) for st in steps for k in ("object", "target", "into") if (x := st.get(k)) is not None}
        wanted |= {id(i) for st in steps for i in st.get("objects", [])}
        for i in getattr(self.semantics, "tentative", []):
            if id(i) in wanted and i.subscene in self.tables and i.category in TEMPLATE_CATEGORIES:
                objs[self.names[i.id]] = self._object(i) | {"tentative": True}

        def named(r) -> dict:
            t = {"kind": r["kind"]}
            if r["kind"] == "tidy_up":
                t.update(table=r["table"], into=self.names[r["into"].instance.id])
            else:
                t.update(object=self.names[r["object"].instance.id], target=self.names[r["target"].instance.id])
            missing = [n for k, n in t.items() if k in ("object", "target", "into") and n not in objs]
            if missing:
                raise TaskAborted(f"{missing} is not on a table of the scan: the robot only manipulates on tables")
            for k in ("object", "target", "into"):
                if k in t:
                    self._take_named_category(objs[t[k]], r[k])
            return t

        task = {"kind": "long", "steps": [named(st) for st in r["steps"]]} if r["kind"] == "long" else named(r)
        world = WorldModel(objects=objs, tables=dict(self.tables), base_map=base_map, points=self._scan_points())
        used = {v for st in task.get("steps", [task]) for v in st.values()}
        self.report["coarse"] = {n: np.round(o["centre"], 3).tolist() for n, o in objs.items() if n in used}
        return world, task

    def search_spots(self, tables=None) -> list:
        """Where on ``tables`` (default: every table of the scan) the scan did not show the top or
        showed something that fused into no instance (``perception.search.search_spots``), each
        table's spots largest first."""
        from tamma_lerobot.perception.search import search_spots

        insts = [*self.semantics.instances, *getattr(self.semantics, "tentative", [])]
        out = []
        for name in tables or sorted(self.tables):
            if name in self.tables and name in self._table_points:
                out += search_spots(self._table_points[name], self.tables[name], insts)
        return out

    def add_search_views(self, frames, table: str) -> list:
        """Segment and fuse the wrist ``frames`` taken over ``table`` on their own and add what they show
        that the scene has not (``perception.search.new_instances``) to its tentative instances, named
        like the others. Returns the added instances."""
        from tamma_lerobot.geometry.pointcloud import depth_to_points
        from tamma_lerobot.perception.search import new_instances
        from tamma_lerobot.perception.semantics import build_semantics
        from tamma_lerobot.perception.views import RGBDView

        views = [RGBDView(np.asarray(f.rgb, np.uint8), np.asarray(f.depth, np.float32), np.asarray(f.T_map_cam, float),
                          f.intrinsics, table, {**getattr(f, "meta", {}), "search": True}).validate() for f in frames]
        found = build_semantics(views, self._segmenter(), completer=self._hole_completer(), keep_segmentations=False,
                                min_views=1)
        seen = [*self.semantics.instances, *getattr(self.semantics, "tentative", [])]
        first = 1 + max((i.id for i in seen), default=-1)
        cands = [dataclasses.replace(i, subscene=table) for i in [*found.instances, *getattr(found, "tentative", [])]]
        added = new_instances(cands, seen, first)
        self.semantics.tentative = [*getattr(self.semantics, "tentative", []), *added]
        for i in added:
            self.names[i.id] = _obj_name(i)
        for v in views:  # what the views saw counts as seen: the next search spots leave it out
            p, ok = depth_to_points(v.depth, v.intrinsics, depth_unit="m", T_base_cam=v.T_map_cam)
            pts = np.asarray(p)[np.asarray(ok)]
            self._table_points[table] = np.concatenate([self._table_points.get(table, np.zeros((0, 3))), pts])
        return added

    def _take_named_category(self, obj: dict, res) -> None:
        """The instruction named the object's category and the query took a confusable sibling (a
        basket the classifier called a pot, a mug called a cup): the user's word wins, and with it the
        category's template (its size, its interior)."""
        q = getattr(res, "query", None)
        if q is None or not q.categories or obj["category"] in q.categories:
            return
        cat = q.categories[0]
        if cat not in TEMPLATE_CATEGORIES:
            return
        spec = template_spec(cat)
        obj.update(category=cat, size=tuple(float(v) for v in spec.size), named_category=True)
        T = obj["T_map_obj"]
        obj["centre"] = (T @ np.r_[0.0, 0.0, spec.size[2] / 2, 1.0])[:3]

    def _scan_points(self) -> np.ndarray:
        return self.memory.model.means.detach().cpu().numpy()[::4]

    # ---- fine -------------------------------------------------------------------------------------
    @staticmethod
    def task_subscenes(world: WorldModel, task: dict) -> list[str]:
        names = [task.get(k) for k in ("object", "target", "into")]
        subs = [world.objects[n]["table"] for n in names if n in world.objects]
        if task.get("table"):
            subs.append(task["table"])
        return sorted({s for s in subs if s})

    def task_objects(self, world: WorldModel, task: dict) -> list[str]:
        names = [task[k] for k in ("object", "target", "into") if task.get(k)]
        if task["kind"] == "tidy_up":
            names += [n for n, o in world.objects.items() if o["table"] == task["table"] and o["category"] in SMALL]
        return list(dict.fromkeys(names))

    def _hole_completer(self):
        """The completer for objects seen as depth holes, or None: only a shape-aware one can give a
        glass object its depth back (a hole fill would put the table there)."""
        return self._completer() if self.cfg.depth_completion in ("shape_prior", "diffusion") else None

    def _completer(self):
        """The configured depth completer (None for ``depth_completion="none"``)."""
        if self.cfg.depth_completion == "none":
            return None
        from tamma_lerobot.perception.depth_completion import make_completer

        kw = {"weights_dir": self.cfg.completion_weights} if self.cfg.depth_completion == "diffusion" else {}
        return make_completer(self.cfg.depth_completion, **kw)

    def _complete_views(self, subscene: str) -> None:
        completer = self._completer()
        if completer is None:
            return
        insts = {i.id: i for i in [*self.semantics.instances, *getattr(self.semantics, "tentative", [])]}
        index = {id(v): i for i, v in enumerate(self.views)}  # the semantics' per-view images follow self.views
        for k, v in enumerate(self.memory.views):
            if v.subscene != subscene:
                continue
            lab = self.semantics.instance_images[index.get(id(v), k)]
            d = v.depth
            for iid in np.unique(lab[lab >= 0]):
                inst = insts.get(int(iid))
                mask = lab == iid
                if inst is None or not (mask & (d <= 0)).any():
                    continue
                try:
                    d = completer.complete(d, rgb=v.rgb, mask=mask, intrinsics=v.intrinsics, T_map_cam=v.T_map_cam,
                                           category=inst.category)
                except Exception as err:  # noqa: BLE001 - keep the measured depth of this view
                    logger.info("depth completion of %s in %s failed: %s", inst.description, v.name, err)
            if self.cfg.depth_completion != "shape_prior":
                d = completer.complete(d, rgb=v.rgb, intrinsics=v.intrinsics, T_map_cam=v.T_map_cam)
            v.depth = d.astype(np.float32)

    def refine(self, world: WorldModel, task: dict, subscenes: list[str]) -> None:
        from tamma_lerobot.perception.pose import PoseError, estimate_pose
        from tamma_lerobot.perception.profile import measured_shape

        for sub in subscenes:
            if sub in self._refined:  # a later step of a long task: already completed and refined
                continue
            self._refined.add(sub)
            self._complete_views(sub)
            if self.cfg.refine_iters:
                w, h = self.cfg.train_resolution
                scale = min(1.0, w / max(v.intrinsics.width for v in self.memory.views_of(sub)))
                self.memory.refine(sub, iters=int(self.cfg.refine_iters), train_scale=scale)
        poses = self.report.setdefault("refined", {})
        for name in self.task_objects(world, task):
            o = world.objects.get(name)
            if o is None or o["table"] not in subscenes or name in world.moved or name in poses:
                continue  # the robot moved it (its pose is where it was let go) or it is estimated already
            table = self.tables[o["table"]]
            try:  # an object the memory does not show well keeps its coarse pose
                pts = self.instance_cloud(o["instance"], o["table"])
                est = estimate_pose(pts, o["category"], plane=np.array([0.0, 0.0, 1.0, -table["height"]]))
            except PoseError as err:
                poses[name] = {"error": str(err)}
                continue
            spec = template_spec(o["category"], est.size, kind=o.get("kind"))
            T = np.asarray(est.T_map_obj, float)
            fine = (T @ np.r_[0.0, 0.0, spec.size[2] / 2, 1.0])[:3]  # the template box's centre, map frame
            if not trust_fine_pose(o["centre"], fine, est.score, self.cfg.fine_max_shift_m,
                                   self.cfg.fine_min_score, category=o["category"]):
                poses[name] = {"kept_coarse": np.round(np.asarray(o["centre"], float), 4).tolist(),
                               "rejected_centre": np.round(fine, 4).tolist(), "score": round(float(est.score), 3),
                               "n_points": int(est.n_points)}
                continue
            # a bowl's wall profile (its base, and so its floor) from the same points; the template takes it
            measured = measured_shape(o["category"], pts, T, est.size)
            world.objects[name].update(T_map_obj=T, size=tuple(float(s) for s in spec.size), centre=fine,
                                       estimated="refined", est_size=tuple(float(s) for s in est.size),
                                       measured=measured or None)
            poses[name] = {"centre": np.round(world.objects[name]["centre"], 4).tolist(), "yaw": round(est.yaw, 3),
                           "score": round(float(est.score), 3), "n_points": int(est.n_points),
                           **({"measured": measured} if measured else {})}

    def instance_cloud(self, instance_id: int, subscene: str, max_points: int = 4000,
                       source: str | None = None) -> np.ndarray:
        """Map points of one instance from the subscene's views.

        ``source="views"``: each view's (completed) depth within the instance's segmentation mask;
        where the mask still has no depth, the refined memory's median depth rendered at that view
        fills it. ``source="memory"``: only the refined memory's median depth at the views, within
        the pixels the memory attributes to the instance. Default: ``policy.pose_source``."""
        from tamma_lerobot.geometry.pointcloud import depth_to_points

        source = source or getattr(self.cfg, "pose_source", "views")
        index = {id(v): k for k, v in enumerate(self.views)}  # the semantics' per-view images follow self.views
        pts = []
        for k, v in enumerate(self.memory.views_of(subscene)):
            if source == "views":
                m = self.semantics.instance_images[index.get(id(v), k)] == instance_id
                if m.sum() < 10:
                    continue
                d = np.where(m, v.depth, 0.0).astype(np.float32)
                holes = m & ~(d > 0)
                if holes.sum() > 0.1 * m.sum():
                    r = self.memory.render(v.T_map_cam, v.intrinsics, subscenes=[subscene])
                    d[holes] = r["depth_median"][holes]
            else:
                r = self.memory.render(v.T_map_cam, v.intrinsics, subscenes=[subscene])
                m = (r["instance"] == instance_id) & (r["depth_median"] > 0)
                if m.sum() < 10:
                    continue
                d = np.where(m, r["depth_median"], 0.0).astype(np.float32)
            p, ok = depth_to_points(d, v.intrinsics, depth_unit="m", T_base_cam=v.T_map_cam)
            pts.append(np.asarray(p)[np.asarray(ok)])
        if not pts:
            from tamma_lerobot.perception.pose import PoseError

            raise PoseError(f"instance {self.names.get(instance_id, instance_id)} is not visible in the "
                            f"{'scan views' if source == 'views' else 'refined memory'} of {subscene}")
        P = np.concatenate(pts)
        if len(P) > max_points:
            P = P[np.random.default_rng(0).choice(len(P), max_points, replace=False)]
        return P

    # ---- imagination ------------------------------------------------------------------------------
    def imagine(self, world: WorldModel, task: dict, report: dict) -> dict | None:
        from tamma_lerobot.perception import imagine as im

        try:
            w, _ = self.cfg.train_resolution
            scale = min(1.0, w / max(v.intrinsics.width for v in self.memory.views))
            window = im.WINDOW_MARGIN if self.cfg.imagine_window else None
            res = im.imagine_placement(self.memory, world, task, iters=int(self.cfg.imagine_iters),
                                       train_scale=scale, window=window)
        except im.ImaginationError as err:
            report["imagination"] = {"error": str(err)}
            return None
        report["imagination"] = {k: v for k, v in res.items() if k != "T_map_obj"}
        return {"object": task["object"], "target": task["target"], "T_map_obj": res["T_map_obj"]}


def _half(intr):
    from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics

    # pixel u' of depth[::2, ::2] is pixel 2u' of the full image
    return PinholeIntrinsics(fx=intr.fx / 2, fy=intr.fy / 2, cx=intr.cx / 2, cy=intr.cy / 2,
                             width=(intr.width + 1) // 2, height=(intr.height + 1) // 2)

