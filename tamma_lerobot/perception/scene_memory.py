"""TaMMa's scene memory: one set of 3D Gaussians for a room of several subscenes (tables), built from
the posed RGB-D views of a scan, queried while it is still being refined, and edited to imagine the
outcome of an action before doing it.

Life cycle:

1. ``SceneMemory.build(views, labels)`` (or ``build_or_load(views, cache_dir, labels)``): the
   *coarse* memory, Gaussians initialised from the unprojected depth of every view (``GaussianModel
   .from_views``: stride-5 pixel subsampling, 1 cm voxels). It answers geometric queries at once:
   ``points_of_instance(id)``, ``instance_centre(id)``, ``subscene_of(id)``, ``render(...)``.
2. ``refine(subscene, iters)``: 3DGS training of that subscene's Gaussians only, on that subscene's
   views (the rest of the scene is rendered too, frozen). ``refine(..., background=True)`` runs it in
   a thread and returns a ``concurrent.futures.Future``; meanwhile every query keeps answering from
   the memory as it was (the coarse one, or the last refinement).
3. Editing, for "imagine before you do it" (usually on ``memory.copy()``): ``remove_instance``,
   ``insert_instance`` (copy or move an instance's Gaussians by a rigid transform into a subscene,
   radius outlier removal on the way), ``finetune`` (the paper's 150 iterations of 0.8 L1 + 0.2
   D-SSIM on the edited subscene's target views), ``render`` (rgb, depth, alpha, instance map).

Threading: the published Gaussians (``self._model``) are never modified in place. A refinement
trains a private copy of its subscene's Gaussians (the rest frozen) outside the lock and, when done,
replaces that subscene's rows of the *current* set under ``self._lock``. An edit first waits until no
refinement touches the subscenes it changes (all of them when its target is inferred), then builds
the new set and publishes it while holding the lock (milliseconds: no training), so nothing
published meanwhile is lost. Readers take the lock only to pick up the current set, so they never
wait for a refinement and always see a consistent set. Refinements of different subscenes may run
at once; a second one of the same subscene waits for the first. ``stop_refining()`` asks running
refinements to stop at their next step (they publish what they have).

Caching: ``save(path)`` / ``load(path, views)`` (a torch file with ``FORMAT_VERSION``; tensors round-trip
bit for bit) and ``build_or_load``, keyed by a SHA-256 of the views' pixels, poses, intrinsics,
subscenes, the labels and the build parameters.
"""

from __future__ import annotations

import hashlib
import os
import threading
from concurrent.futures import Future
from pathlib import Path

import numpy as np
import torch

from tamma_lerobot.perception.gaussians.model import PARAM_NAMES, GaussianModel
from tamma_lerobot.perception.gaussians.rasterizer import quat_multiply, rasterize, rotmat_to_quat
from tamma_lerobot.perception.gaussians.trainer import FitReport, evaluate, fit
from tamma_lerobot.perception.views import RGBDView, validate_views

FORMAT = "tamma-scene-memory"
FORMAT_VERSION = 1
ROOM = "room"
RENDER_TILE = 8  # measured faster than 16 on CPU at 160x120 (benchmarks/bench_gaussians.py)
RENDER_K_CAP = 1024


def default_device() -> str:
    return "cuda" if torch.cuda.is_available() else "cpu"


class SceneMemoryError(ValueError):
    """A request the scene memory cannot serve; the message names the cause and the fix."""


def views_key(views: list[RGBDView], labels=None, params: dict | None = None) -> str:
    """SHA-256 (hex) of everything the coarse memory is built from."""
    h = hashlib.sha256(f"{FORMAT}:{FORMAT_VERSION}:{sorted((params or {}).items())!r}".encode())
    for i, v in enumerate(views):
        intr = v.intrinsics
        h.update(repr((str(v.subscene), intr.fx, intr.fy, intr.cx, intr.cy, intr.width, intr.height)).encode())
        h.update(np.ascontiguousarray(v.rgb, dtype=np.uint8).tobytes())
        h.update(np.ascontiguousarray(v.depth, dtype=np.float32).tobytes())
        h.update(np.ascontiguousarray(v.T_map_cam, dtype=np.float64).tobytes())
        if labels is not None:
            h.update(np.ascontiguousarray(labels[i], dtype=np.int64).tobytes())
    return h.hexdigest()


def radius_outlier_mask(points: np.ndarray, radius: float = 0.1, min_neighbours: int = 100) -> np.ndarray:
    """True for points with at least ``min_neighbours`` other points within ``radius`` (Open3D's
    ``remove_radius_outlier``, computed with a k-d tree)."""
    from scipy.spatial import cKDTree

    if len(points) == 0:
        return np.zeros(0, bool)
    counts = cKDTree(points).query_ball_point(points, r=radius, return_length=True) - 1
    return counts >= min_neighbours


class SceneMemory:
    def __init__(self, model: GaussianModel, views: list[RGBDView] | None = None, *, instance_names=None,
                 key: str | None = None, meta: dict | None = None):
        self._model = model
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._busy: set[str] = set()
        self._stop = threading.Event()
        self.views: list[RGBDView] = list(views) if views is not None else []
        if isinstance(instance_names, (list, tuple)):
            instance_names = {i: str(n) for i, n in enumerate(instance_names)}
        self.instance_names: dict[int, str] = dict(instance_names or {})
        self.key = key
        self.meta = dict(meta or {})
        self.meta.setdefault("refined_iters", {})
        self.from_cache = False
        self.cache_path: Path | None = None
        self.last_report: FitReport | None = None

    # ---- construction ---------------------------------------------------------------------------
    @classmethod
    def build(cls, views: list[RGBDView], labels=None, *, subsample: int = 5, voxel_m: float = 0.01,
              init_opacity: float = 0.7, instance_names=None, device=None) -> SceneMemory:
        """The coarse memory of a scan: every view of every subscene (and the room overviews).
        ``labels``: optional list of (H, W) int arrays of global instance ids per view (-1 = none).
        ``instance_names``: id -> name (a dict, or a list indexed by id). ``device``: where the
        Gaussians live (default CUDA when available, else CPU)."""
        views = validate_views(list(views))
        device = device or default_device()
        params = {"subsample": subsample, "voxel_m": voxel_m, "init_opacity": init_opacity}
        model = GaussianModel.from_views(views, subsample, labels, voxel_m=voxel_m, init_opacity=init_opacity,
                                         device=device)
        return cls(model, views, instance_names=instance_names, key=views_key(views, labels, params),
                   meta={"build": params})

    @classmethod
    def build_or_load(cls, views: list[RGBDView], cache_dir: str | Path, labels=None, **build_kw) -> SceneMemory:
        """``load`` the memory cached for exactly these views (and labels and build parameters) from
        ``cache_dir``, or ``build`` and cache it. ``memory.from_cache`` says which; ``memory.save()``
        later writes a refined memory back to the same cache file."""
        views = validate_views(list(views))
        params = {"subsample": build_kw.get("subsample", 5), "voxel_m": build_kw.get("voxel_m", 0.01),
                  "init_opacity": build_kw.get("init_opacity", 0.7)}
        key = views_key(views, labels, params)
        path = Path(cache_dir) / f"scene_memory_{key[:20]}.pt"
        if path.exists():
            mem = cls.load(path, views)
            if mem.key != key:
                raise SceneMemoryError(f"{path} holds a memory of other views (key mismatch): delete it to rebuild")
            mem.from_cache = True
            if build_kw.get("instance_names") is not None:
                names = build_kw["instance_names"]
                mem.instance_names = ({i: str(n) for i, n in enumerate(names)} if isinstance(names, (list, tuple))
                                      else dict(names))
        else:
            mem = cls.build(views, labels, **build_kw)
            mem.save(path)
        mem.cache_path = path
        return mem

    def save(self, path: str | Path | None = None) -> Path:
        """Write the memory (Gaussians, names, key, meta; not the views) to a torch file."""
        path = Path(path) if path is not None else self.cache_path
        if path is None:
            raise SceneMemoryError("save(): no path given and this memory has no cache file; pass a path")
        with self._lock:
            state = self._model.state()
        blob = {"format": FORMAT, "version": FORMAT_VERSION, "model": state, "instance_names": self.instance_names,
                "key": self.key, "meta": self.meta}
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + f".tmp{os.getpid()}_{threading.get_ident()}")
        torch.save(blob, tmp)
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | Path, views: list[RGBDView] | None = None, device=None) -> SceneMemory:
        """A memory written by ``save``. Pass the scan's ``views`` to ``refine`` or ``evaluate`` it later."""
        path = Path(path)
        if not path.exists():
            raise SceneMemoryError(f"{path} does not exist: build the memory first (SceneMemory.build / build_or_load)")
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)  # tensors and plain containers only
        except Exception as e:
            raise SceneMemoryError(f"{path} is not a readable scene-memory file ({e}); delete it and rebuild") from e
        if not isinstance(blob, dict) or blob.get("format") != FORMAT:
            raise SceneMemoryError(f"{path} is not a scene-memory file; delete it and rebuild")
        if blob.get("version") != FORMAT_VERSION:
            raise SceneMemoryError(f"{path} has scene-memory format version {blob.get('version')}, this code reads "
                                   f"version {FORMAT_VERSION}: delete the file and rebuild from the scan")
        mem = cls(GaussianModel.from_state(blob["model"], device or default_device()),
                  validate_views(views) if views else None,
                  instance_names=blob.get("instance_names"), key=blob.get("key"), meta=blob.get("meta"))
        return mem

    def copy(self) -> SceneMemory:
        """An independent copy (same views) to edit without touching this memory."""
        with self._lock:
            model = self._model.subset(slice(None))
        mem = SceneMemory(model, self.views, instance_names=self.instance_names, key=self.key,
                          meta={k: (dict(v) if isinstance(v, dict) else v) for k, v in self.meta.items()})
        return mem

    # ---- state ----------------------------------------------------------------------------------
    @property
    def model(self) -> GaussianModel:
        """The current Gaussians (do not modify in place: they may be read by other threads)."""
        with self._lock:
            return self._model

    @property
    def subscenes(self) -> list[str]:
        return list(self.model.subscene_names)

    @property
    def n_gaussians(self) -> int:
        return len(self.model)

    def views_of(self, subscene: str) -> list[RGBDView]:
        return [v for v in self.views if str(v.subscene) == subscene]

    def instance_ids(self) -> list[int]:
        inst = self.model.instance
        return [int(i) for i in torch.unique(inst[inst >= 0]).tolist()]

    def _name(self, instance_id: int) -> str:
        n = self.instance_names.get(int(instance_id))
        return f"{instance_id} ({n})" if n else str(instance_id)

    def instance_id(self, name: str) -> int:
        """The id of an instance by the name given in ``instance_names``."""
        for i, n in self.instance_names.items():
            if n == name:
                return int(i)
        raise SceneMemoryError(f"no instance named {name!r}; known names: {sorted(self.instance_names.values())}")

    def _sidx(self, subscene: str, model: GaussianModel | None = None) -> int:
        names = (model or self.model).subscene_names
        if subscene not in names:
            raise SceneMemoryError(f"unknown subscene {subscene!r}: this memory has {names}; scan it first "
                                   "(sim_scan / the tamma_scanner teleoperator) or check the name")
        return names.index(subscene)

    def _instance_mask(self, model: GaussianModel, instance_id: int) -> torch.Tensor:
        mask = model.instance == int(instance_id)
        if not bool(mask.any()):
            known = [int(i) for i in torch.unique(model.instance[model.instance >= 0]).tolist()]
            raise SceneMemoryError(f"instance {self._name(instance_id)} is not in the scene memory (known ids: "
                                   f"{known}); ids are the instance labels passed to SceneMemory.build")
        return mask

    # ---- queries (coarse at once; refined once refinement has finished) -------------------------
    def points_of_instance(self, instance_id: int) -> np.ndarray:
        """(M, 3) map-frame centres of the Gaussians labelled ``instance_id``."""
        model = self.model
        return model.means.detach()[self._instance_mask(model, instance_id)].cpu().numpy().astype(np.float64)

    def instance_bounds(self, instance_id: int, q: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds of the instance's Gaussians, the ``q`` and ``100 - q`` percentiles."""
        p = self.points_of_instance(instance_id)
        return np.percentile(p, q, axis=0), np.percentile(p, 100 - q, axis=0)

    def instance_centre(self, instance_id: int) -> np.ndarray:
        """Centre of the instance's robust bounding box (2nd-98th percentiles), map frame."""
        lo, hi = self.instance_bounds(instance_id)
        return (lo + hi) / 2

    def subscene_of(self, instance_id: int) -> str:
        """The subscene most of the instance's Gaussians belong to (the room only if no table does)."""
        model = self.model
        s = model.subscene[self._instance_mask(model, instance_id)]
        names = model.subscene_names
        counts = torch.bincount(s, minlength=len(names))
        if ROOM in names and counts.sum() > counts[names.index(ROOM)]:
            counts[names.index(ROOM)] = 0
        return names[int(torch.argmax(counts))]

    # ---- refinement -----------------------------------------------------------------------------
    def refine(self, subscene: str, iters: int = 300, *, background: bool = False, holdout_every: int = 0,
               eval_views=None, **fit_kw) -> FitReport | Future:
        """Train ``subscene``'s Gaussians (3DGS with densification) on its views for ``iters`` steps.
        ``holdout_every=k`` keeps every k-th view out of training and reports PSNR / depth MAE on them
        before and after (``FitReport.before`` / ``.after``); ``fit_kw`` go to ``trainer.fit`` (e.g.
        ``train_scale=0.5``). ``background=True`` returns a ``Future`` of the report at once."""
        views = self.views_of(subscene)
        self._sidx(subscene)
        if not views:
            have = sorted({str(v.subscene) for v in self.views})
            raise SceneMemoryError(f"subscene {subscene!r} has no views in this memory (views of {have}); pass the "
                                   "scan's views to SceneMemory.load(path, views) or scan the subscene")
        out = [bool(holdout_every) and i % holdout_every == holdout_every - 1 for i in range(len(views))]
        train = [v for v, o in zip(views, out, strict=True) if not o]
        held = [v for v, o in zip(views, out, strict=True) if o] or None
        if eval_views is not None:
            held = validate_views(list(eval_views))
        if not train:
            raise SceneMemoryError(f"holdout_every={holdout_every} leaves no training view of {subscene!r}")
        kw = {"tile": RENDER_TILE, "k_cap": RENDER_K_CAP, **fit_kw}
        if not background:
            return self._train(subscene, train, iters, held, kw)
        fut: Future = Future()

        def run():
            try:
                fut.set_result(self._train(subscene, train, iters, held, kw))
            except BaseException as e:  # noqa: BLE001
                fut.set_exception(e)

        threading.Thread(target=run, name=f"refine-{subscene}", daemon=True).start()
        return fut

    def _edit(self, subscenes, fn):
        """Run ``fn(model) -> (new_model, result)`` under the lock once no refinement touches
        ``subscenes``, publish ``new_model``; edits are quick (no training), so holding the lock is fine
        and no refinement can publish in between (which would be lost)."""
        subscenes = set(subscenes)
        with self._cond:
            self._cond.wait_for(lambda: not (self._busy & subscenes))
            new, result = fn(self._model)
            self._model = new
            return result

    def _train(self, subscene: str, views, iters: int, eval_views, fit_kw) -> FitReport:
        with self._cond:
            self._cond.wait_for(lambda: subscene not in self._busy)
            self._busy.add(subscene)
            model = self._model
        try:
            sidx = self._sidx(subscene, model)
            mask = model.subscene == sidx
            sub, frozen = model.subset(mask), model.subset(~mask)
            report = fit(sub, views, iters, frozen=frozen, eval_views=eval_views,
                         should_stop=self._stop.is_set, **fit_kw)
            with self._lock:
                cur = self._model  # other subscenes may have changed meanwhile: keep their current state
                self._model = GaussianModel.concat([cur.subset(cur.subscene != sidx), sub])
                it = self.meta["refined_iters"]
                it[subscene] = it.get(subscene, 0) + report.iters
            self.last_report = report
            return report
        finally:
            with self._cond:
                self._busy.discard(subscene)
                self._cond.notify_all()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until no refinement is running; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._busy, timeout)

    def stop_refining(self) -> None:
        """Ask running refinements to stop at their next step (they publish what they have)."""
        self._stop.set()
        self.wait()
        self._stop.clear()

    @property
    def refining(self) -> list[str]:
        with self._lock:
            return sorted(self._busy)

    # ---- editing --------------------------------------------------------------------------------
    def remove_instance(self, instance_id: int) -> int:
        """Delete the instance's Gaussians; returns how many."""

        def fn(model):
            mask = self._instance_mask(model, instance_id)
            return model.subset(~mask), int(mask.sum())

        return self._edit(self._subscenes_touched(instance_id), fn)

    def insert_instance(self, instance_id: int, T_delta, subscene: str | None = None, *, copy: bool = False,
                        new_id: int | None = None, radius_m: float = 0.1, min_neighbours: int = 100) -> int:
        """Move (or, with ``copy=True``, copy) the instance's Gaussians by the rigid map-frame transform
        ``T_delta`` (``p' = T_delta @ p``) into ``subscene`` (default: the subscene of the Gaussians
        nearest to where it lands). Before the move, Gaussians with fewer than ``min_neighbours`` others
        of the instance within ``radius_m`` are dropped (the paper's radius-0.1 / 100-neighbour
        outlier removal; ``min_neighbours`` is lowered to 10 % of the instance's Gaussians, at least 3,
        so that a small object is not removed whole). Returns the id of the inserted instance (the same
        id when moving; ``new_id`` or the largest id + 1 when copying)."""
        T = np.asarray(T_delta, float)
        if T.shape != (4, 4) or not np.isfinite(T).all() or np.abs(T[:3, :3] @ T[:3, :3].T - np.eye(3)).max() > 1e-5:
            raise SceneMemoryError("T_delta must be a rigid 4x4 transform (orthonormal rotation, finite translation)")
        subs = self._subscenes_touched(instance_id) | ({subscene} if subscene else set(self.model.subscene_names))

        def fn(model):
            return self._insert(model, instance_id, T, subscene, copy, new_id, radius_m, min_neighbours)

        return self._edit(subs, fn)

    def _insert(self, model, instance_id, T, subscene, copy, new_id, radius_m, min_neighbours):
        mask = self._instance_mask(model, instance_id)
        if subscene is not None:
            self._sidx(subscene, model)
        obj = model.subset(mask)
        pts = obj.means.detach().cpu().numpy()
        k = min(int(min_neighbours), max(3, int(0.1 * len(pts))))
        good = radius_outlier_mask(pts, radius_m, k)
        if not good.any():
            raise SceneMemoryError(f"instance {self._name(instance_id)}: every Gaussian failed the radius "
                                   f"outlier test ({k} neighbours within {radius_m} m); lower min_neighbours")
        obj = obj.subset(torch.as_tensor(good, device=obj.device))
        Rt = torch.as_tensor(T[:3, :3], dtype=torch.float32, device=obj.device)
        tt = torch.as_tensor(T[:3, 3], dtype=torch.float32, device=obj.device)
        with torch.no_grad():
            obj.means.copy_(obj.means @ Rt.T + tt)
            obj.quats.copy_(quat_multiply(rotmat_to_quat(Rt)[None].expand_as(obj.quats), obj.quats))
        rest = model if copy else model.subset(~mask)
        if subscene is None:
            subscene = self._nearest_subscene(rest, obj.means.detach())
        if copy:
            ids = model.instance
            # after every id a Gaussian has and every named one (a name with no Gaussians, as an object
            # no view showed, is still that object's id)
            new_id = int(new_id) if new_id is not None else 1 + max(int(ids.max()), *self.instance_names, -1)
            if bool((ids == new_id).any()) or new_id in self.instance_names:
                raise SceneMemoryError(f"new_id {new_id} is already an instance; pick an unused id")
        else:
            new_id = int(instance_id) if new_id is None else int(new_id)
        obj.instance.fill_(new_id)
        obj.subscene.fill_(self._sidx(subscene, model))
        if copy and instance_id in self.instance_names:
            self.instance_names.setdefault(new_id, f"{self.instance_names[instance_id]}_copy")
        return GaussianModel.concat([rest, obj]), new_id

    def _subscenes_touched(self, instance_id: int) -> set[str]:
        model = self.model
        s = torch.unique(model.subscene[self._instance_mask(model, instance_id)]).tolist()
        return {model.subscene_names[i] for i in s}

    @staticmethod
    def _nearest_subscene(model: GaussianModel, pts: torch.Tensor, k: int = 50) -> str:
        from scipy.spatial import cKDTree

        names = model.subscene_names
        m = model.subscene != names.index(ROOM) if ROOM in names else torch.ones(len(model), dtype=torch.bool)
        if not bool(m.any()):
            m = torch.ones(len(model), dtype=torch.bool)
        cand = model.means.detach()[m].cpu().numpy()
        subs = model.subscene[m].cpu().numpy()
        _, idx = cKDTree(cand).query(pts.mean(0, keepdim=True).cpu().numpy(), k=min(k, len(cand)))
        return names[int(np.bincount(subs[np.atleast_1d(idx).ravel()]).argmax())]

    def finetune(self, subscene: str, views: list[RGBDView], iters: int = 150, l1: float = 0.8, dssim: float = 0.2,
                 **fit_kw) -> float:
        """Fine-tune ``subscene``'s Gaussians on ``views`` (e.g. the edited subscene's target images)
        with ``l1 * L1 + dssim * (1 - SSIM)``, no densification, no depth term unless
        ``depth_weight`` is given; only the Gaussians that reach a view are rendered (``fit(cull=True)``).
        Returns iterations per second (the report is ``last_report``)."""
        views = validate_views(list(views))
        self._sidx(subscene)
        kw = {"tile": RENDER_TILE, "k_cap": RENDER_K_CAP, "strategy": None, "depth_weight": 0.0, "cull": True,
              **fit_kw}
        report = self._train(subscene, views, iters, None, {"l1_weight": l1, "dssim_weight": dssim, **kw})
        return report.its_per_s

    # ---- rendering ------------------------------------------------------------------------------
    @torch.no_grad()
    def render(self, T_map_cam, intrinsics, *, subscenes: list[str] | None = None, background=None,
               instances: bool = True, tile: int = RENDER_TILE, k_cap: int = RENDER_K_CAP) -> dict:
        """Render the memory (or only ``subscenes``) from a camera: numpy ``rgb`` (H, W, 3) float in [0, 1],
        ``depth`` (H, W) m (alpha-normalised expected z, 0 where nothing), ``depth_median`` (z where the
        transmittance crosses 0.5: robust to the few % that leak through a surface; 0 where alpha
        stays below 0.5), ``alpha``, ``instance`` (H, W) int64 (the
        instance with the largest composited weight where it carries at least half the pixel's alpha,
        else -1) and ``instance_weight``; ``stats`` as in ``rasterize``."""
        model = self.model
        if subscenes is not None:
            idx = torch.tensor([self._sidx(s, model) for s in subscenes], device=model.device)
            model = model.subset(torch.isin(model.subscene, idx))
        extra, ids = None, None
        if instances:
            ids, inv = torch.unique(model.instance, return_inverse=True)
            extra = torch.nn.functional.one_hot(inv, len(ids)).float() if len(ids) else None
        p = [getattr(model, k).detach() for k in PARAM_NAMES]
        out = rasterize(*p, T_map_cam, intrinsics, tile=tile, k_cap=k_cap, extra_channels=extra, background=background,
                        median_depth=True)
        res = {k: out[k].cpu().numpy() for k in ("rgb", "depth", "depth_median", "alpha")}
        res["rgb"] = np.clip(res["rgb"], 0.0, 1.0)
        H, W = res["depth"].shape
        if extra is not None:
            e = out["extra"]
            wmax, arg = e.max(-1)
            inst = ids[arg]
            inst = torch.where((inst >= 0) & (wmax >= 0.5 * out["alpha"]) & (out["alpha"] > 0.05), inst,
                               torch.full_like(inst, -1))
            res["instance"], res["instance_weight"] = inst.cpu().numpy(), wmax.cpu().numpy()
        else:
            res["instance"], res["instance_weight"] = np.full((H, W), -1, np.int64), np.zeros((H, W), np.float32)
        res["stats"] = out["stats"]
        return res

    def evaluate(self, views: list[RGBDView], **kw) -> dict:
        """PSNR (dB) and depth MAE (m) of renders of the whole memory against ``views``."""
        views = validate_views(list(views))
        return evaluate(self.model, views, **{"tile": RENDER_TILE, "k_cap": RENDER_K_CAP, **kw})


__all__ = ["FORMAT_VERSION", "SceneMemory", "SceneMemoryError", "radius_outlier_mask", "views_key"]
