"""Category-level 6-DoF pose and size of a table-top object from depth alone.

``estimate_pose`` takes either the object's points in the map frame (a crop around one object,
some of the table around it helps) or a depth image with its intrinsics, camera pose and an object mask,
and returns a ``PoseEstimate``: ``T_map_obj`` (origin at the centre of the bottom face, z up: the
simulator's object frame), the estimated ``size`` (x, y, z), a fitness ``score``, ``rmse`` and the
category's ``symmetry``.

Pipeline (all on the CPU, numpy + Open3D + scipy):

1. Support plane: ``geometry.planes.fit_support_plane``, seeded RANSAC with a gravity prior (normal
   within ``max_tilt_deg`` of the map's +z; numpy, because Open3D's multi-threaded ``segment_plane`` is
   not reproducible run to run). The
   normal is the object's up axis and its bottom lies on the plane: objects stand upright on the
   table, so the estimate is 4-DoF + size in the plane frame, lifted to 6-DoF by the plane.
2. Points more than ``clearance_m`` above the plane, voxel down-sampling, Open3D DBSCAN, the largest
   cluster is the object; Open3D normals oriented towards the camera.
3. Multi-start ICP against the category template (``templates.get_template``): point-to-plane
   residuals from each observed point to its nearest normal-compatible template point, Geman-McClure
   weights, a point-to-point term, a template-to-observation term (template points facing the camera
   pulled to the nearest observed point: without it a box's size cannot shrink) and a scale
   ``(s, s, s_z)`` with a weak prior around the template's size. This ICP is a gravity-constrained
   Gauss-Newton over (x, y, yaw, log s, log s_z) written here: Open3D's ``registration_icp`` solves a
   6-DoF rigid motion (no per-axis scale, no up-axis constraint), so it is not used for the solve.
   ``n_yaw_starts`` per full turn cover one symmetry period (one start for continuous symmetry), each
   start translated so that the template's visible part (``hidden_point_removal``) sits on the
   observed centroid; the best three are refined, and a poor best fit (fitness < 0.9) hops +-2 cm /
   +-8.6 deg and refines again.
4. Scoring, symmetry-aware: yaw is searched and reported modulo the category's symmetry. Candidates
   are ranked by fitness, the mean distance truncated at 3 cm (what tells a mug's yaw apart: its
   handle points lie centimetres from a template turned the wrong way), the coverage of the template's
   visible points (``hidden_point_removal``) and, with a depth image, a free-space term (template
   points in front of observed surfaces, i.e. in space seen to be empty). A mug whose handle is hidden
   behind its body is ambiguous in yaw: ties (within 0.03) go to the handle pointing straight away from
   the camera, the middle of the hidden arc.

``segment_tabletop`` finds table-top clusters in a depth image without masks (plane + DBSCAN) so the
module runs standalone.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from tamma_lerobot.geometry import planes
from tamma_lerobot.geometry.transforms import pose, rot_z
from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics
from tamma_lerobot.perception.templates import GENERIC, Symmetry, Template, get_template


class PoseError(ValueError):
    """The pose cannot be estimated (bad input, empty crop, too few points, no support plane); the
    message names the cause and the fix."""


# ---- small geometry helpers --------------------------------------------------------------------
def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def plane_frame(plane: np.ndarray, origin_hint: np.ndarray) -> np.ndarray:
    """4x4 ``T_map_G``: z along the plane's normal, x along the map's x projected on the plane, origin the
    projection of ``origin_hint`` on the plane."""
    n = np.asarray(plane[:3], float)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = _unit(ref - (ref @ n) * n)
    y = np.cross(n, x)
    o = np.asarray(origin_hint, float)
    o = o - (n @ o + plane[3]) * n
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, n])
    T[:3, 3] = o
    return T


def _as_points(points, what: str = "points_map") -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] < 3:
        raise PoseError(f"{what} has shape {p.shape}: pass an (N, 3) array of map-frame points in metres")
    p = p[:, :3]
    if len(p) == 0:
        raise PoseError(
            f"{what} is empty (empty crop): no points to estimate from; check the depth and the crop box"
        )
    bad = ~np.isfinite(p).all(axis=1)
    if bad.all():
        raise PoseError(
            f"{what}: all {len(p)} points are NaN/inf (empty crop); check the depth and the crop box"
        )
    return p[~bad]


def _check_plane(plane) -> np.ndarray:
    pl = np.asarray(plane, float).reshape(-1)
    if pl.shape != (4,) or not np.isfinite(pl).all() or np.linalg.norm(pl[:3]) < 1e-9:
        raise PoseError(f"plane {plane!r}: pass (a, b, c, d) with a*x + b*y + c*z + d = 0 in the map frame")
    pl = pl / np.linalg.norm(pl[:3])
    return -pl if pl[2] < 0 else pl  # normal up (map +z)


# ---- support plane -----------------------------------------------------------------------------
def fit_support_plane(
    points_map,
    *,
    dist_m: float = 0.005,
    up=(0.0, 0.0, 1.0),
    max_tilt_deg: float = 20.0,
    min_inliers: int = 100,
    min_fraction: float = 0.05,
    max_planes: int = 3,
    prefer: str = "highest",
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """``geometry.planes.fit_support_plane`` (seeded RANSAC with the gravity prior: the normal within
    ``max_tilt_deg`` of ``up``; ``prefer`` the highest or the largest plane) on the finite points,
    raising ``PoseError`` with what to do when there is no plane. Returns ``(plane (a, b, c, d) with
    the normal towards up, inlier mask over the finite points)``."""
    if prefer not in planes.PREFER:
        raise PoseError(f"prefer={prefer!r}: use 'highest' or 'largest'")
    p = _as_points(points_map)
    if len(p) < max(3, min_inliers):
        raise PoseError(
            f"no support plane: only {len(p)} points (need {min_inliers}); include some of the table "
            "around the object in the crop, or pass plane=(a, b, c, d)"
        )
    try:
        return planes.fit_support_plane(p, dist_m=dist_m, up=up, max_tilt_deg=max_tilt_deg,
                                        min_inliers=min_inliers, min_fraction=min_fraction,
                                        max_planes=max_planes, prefer=prefer, seed=seed)
    except planes.PlaneNotFound as e:
        raise PoseError(
            f"no support plane: {e}; include more of the table in the crop, or pass plane=(a, b, c, d) / "
            "table_normal"
        ) from None


# ---- depth helpers -----------------------------------------------------------------------------
def _check_depth_inputs(depth, intrinsics, T_map_cam) -> tuple[np.ndarray, PinholeIntrinsics, np.ndarray]:
    if not isinstance(intrinsics, PinholeIntrinsics):
        if isinstance(intrinsics, dict):
            intrinsics = PinholeIntrinsics.from_dict(intrinsics)
        else:
            raise PoseError(
                "intrinsics missing: pass PinholeIntrinsics(fx, fy, cx, cy, width, height) with the depth"
            )
    d = np.asarray(depth)
    if d.ndim == 3 and d.shape[-1] == 1:
        d = d[..., 0]
    if d.shape != (intrinsics.height, intrinsics.width):
        raise PoseError(
            f"depth has shape {d.shape} but the intrinsics describe {intrinsics.height}x{intrinsics.width}"
        )
    if not np.issubdtype(d.dtype, np.floating):
        raise PoseError(f"depth is {d.dtype}: pass float metres (uint16 millimetres / 1000)")
    d = np.where(np.isfinite(d) & (d > 0), d, 0.0).astype(np.float32)
    if not (d > 0).any():
        raise PoseError("depth is all zero/invalid: no points to estimate a pose from")
    T = np.asarray(T_map_cam, float) if T_map_cam is not None else None
    if T is None or T.shape != (4, 4) or not np.isfinite(T).all():
        raise PoseError("T_map_cam missing or not a finite 4x4 camera pose (p_map = T_map_cam @ p_cam)")
    return d, intrinsics, T


def backproject(
    depth: np.ndarray,
    intr: PinholeIntrinsics,
    T_map_cam: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    stride: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) of the valid (> 0) pixels, in the map frame when ``T_map_cam`` is given, and their
    pixel indices (N, 2) as (v, u)."""
    d = depth[::stride, ::stride]
    ok = d > 0
    if mask is not None:
        ok &= mask[::stride, ::stride]
    v, u = np.nonzero(ok)
    v, u = v * stride, u * stride
    z = depth[v, u].astype(np.float64)
    p = np.stack([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z], 1)
    if T_map_cam is not None:
        p = p @ T_map_cam[:3, :3].T + T_map_cam[:3, 3]
    return p, np.stack([v, u], 1)


def height_above_plane(
    depth: np.ndarray, intr: PinholeIntrinsics, T_map_cam: np.ndarray, plane
) -> np.ndarray:
    """(H, W) float32 signed height of every pixel's point above the map-frame ``plane`` (0 where no
    depth), without building the point cloud: h = z * (n_cam . ray) + (n . t + d)."""
    n_c = T_map_cam[:3, :3].T @ np.asarray(plane[:3], float)
    off = float(np.asarray(plane[:3], float) @ T_map_cam[:3, 3] + plane[3])
    xn = ((np.arange(intr.width) - intr.cx) / intr.fx).astype(np.float32)
    yn = ((np.arange(intr.height) - intr.cy) / intr.fy).astype(np.float32)
    g = np.float32(n_c[0]) * xn[None, :] + np.float32(n_c[1]) * yn[:, None] + np.float32(n_c[2])
    return np.where(depth > 0, depth * g + np.float32(off), 0.0).astype(np.float32)


# ---- table-top segmentation --------------------------------------------------------------------
@dataclass
class TabletopCluster:
    points_map: np.ndarray = field(repr=False)
    mask: np.ndarray = field(repr=False)  # (H, W) bool, full resolution
    centroid: np.ndarray
    height_m: float  # highest point above the plane
    n_pixels: int


@dataclass
class TabletopScene:
    plane: np.ndarray  # (a, b, c, d), map frame, normal up
    clusters: list[TabletopCluster]
    table_mask: np.ndarray = field(repr=False)  # (H, W) pixels on the plane

    def nearest(self, p_map) -> TabletopCluster:
        if not self.clusters:
            raise PoseError("no table-top clusters: nothing stands on the support plane in this view")
        p = np.asarray(p_map, float)
        return min(self.clusters, key=lambda c: float(np.linalg.norm(c.centroid - p)))


def segment_tabletop(
    depth,
    intrinsics,
    T_map_cam,
    *,
    plane=None,
    stride: int = 2,
    plane_dist_m: float = 0.006,
    clearance_m: float = 0.006,
    max_height_m: float = 0.45,
    eps_m: float = 0.012,
    min_cluster_pixels: int = 60,
    touch_m: float = 0.03,
    seed: int = 0,
) -> TabletopScene:
    """Table-top object clusters of one depth frame without masks: the support plane (RANSAC with the
    gravity prior, unless ``plane`` is given), the points between ``clearance_m`` and ``max_height_m``
    above it whose projection lies over the table's extent, Open3D DBSCAN (``eps_m``) on every
    ``stride``-th pixel; a cluster must reach down to within ``touch_m`` of the plane (it stands on
    it). Masks are full resolution."""
    import open3d as o3d
    from scipy.spatial import ConvexHull

    d, intr, T = _check_depth_inputs(depth, intrinsics, T_map_cam)
    P, vu = backproject(d, intr, T, stride=stride)
    if plane is None:
        rng = np.random.default_rng(seed)
        sub = P if len(P) <= 30000 else P[rng.choice(len(P), 30000, replace=False)]
        plane, _ = fit_support_plane(sub, dist_m=plane_dist_m, min_inliers=200, seed=seed)
    plane = _check_plane(plane)
    h = P @ plane[:3] + plane[3]
    on = np.abs(h) < plane_dist_m
    Tg = plane_frame(plane, P[on].mean(0) if on.any() else P.mean(0))
    xy = (P - Tg[:3, 3]) @ Tg[:3, :2]
    above = (h > clearance_m) & (h < max_height_m)
    if on.sum() >= 3:
        hull = ConvexHull(xy[on])
        inside = (hull.equations[:, :2] @ xy.T + hull.equations[:, 2:3] <= 0.02).all(axis=0)
        above &= inside
    H, W = d.shape
    full_h = height_above_plane(d, intr, T, plane)
    table_mask = (d > 0) & (np.abs(full_h) < plane_dist_m)
    clusters: list[TabletopCluster] = []
    if above.sum() >= min_cluster_pixels // (stride * stride):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P[above]))
        labels = np.asarray(pc.cluster_dbscan(eps=eps_m, min_points=8))
        lab_img = np.full((-(-H // stride), -(-W // stride)), -1, np.int32)
        sel_vu = vu[above] // stride
        lab_img[sel_vu[:, 0], sel_vu[:, 1]] = labels
        up_lab = np.repeat(np.repeat(lab_img, stride, 0), stride, 1)[:H, :W]
        full_above = (d > 0) & (full_h > clearance_m) & (full_h < max_height_m)
        # fill the full-res pixels between strided samples with the nearest label
        from scipy.ndimage import grey_dilation

        up_lab = np.where(up_lab >= 0, up_lab, -1)
        dil = grey_dilation(up_lab + 1, size=(stride + 1, stride + 1)) - 1
        for k in range(labels.max() + 1 if len(labels) else 0):
            sel = labels == k
            n = int(sel.sum())
            if n * stride * stride < min_cluster_pixels:
                continue
            pts = P[above][sel]
            hk = h[above][sel]
            if hk.min() > touch_m:
                continue
            m = full_above & (dil == k)
            clusters.append(TabletopCluster(pts, m, pts.mean(0), float(hk.max()), int(m.sum())))
    return TabletopScene(plane, clusters, table_mask)


# ---- pose estimate -----------------------------------------------------------------------------
@dataclass
class PoseEstimate:
    category: str
    T_map_obj: np.ndarray  # 4x4, origin at the bottom centre, z up
    size: tuple  # (x, y, z) m, estimated: the template's bounding box times the fitted scale
    score: float  # fitness: fraction of object points with a compatible template surface within 1 cm
    rmse: float  # m, of those inlier points (distance to the nearest template point)
    symmetry: Symmetry
    n_points: int
    plane: np.ndarray
    free_space: float | None = None  # fraction of the template's projected points in seen-empty space
    scale: tuple = (1.0, 1.0, 1.0)
    time_s: float = 0.0
    candidates: list = field(default_factory=list, repr=False)  # (yaw, cost) of the refined starts

    @property
    def yaw(self) -> float:
        """Yaw of the object's x axis about the plane normal, from the map's x projected on the plane
        (modulo the symmetry; 0 for continuous symmetry)."""
        R = self.T_map_obj[:3, :3]
        Tg = plane_frame(self.plane, self.T_map_obj[:3, 3])
        x = Tg[:3, :3].T @ R[:, 0]
        return self.symmetry.canonical_yaw(math.atan2(x[1], x[0]))

    @property
    def up(self) -> np.ndarray:
        return self.T_map_obj[:3, 2].copy()

    @property
    def centre(self) -> np.ndarray:
        """Map position of the estimated bounding box's centre (the simulator's ``centre``)."""
        tpl = get_template(self.category)
        c = np.asarray(tpl.bbox_centre) * np.asarray(self.scale)
        return self.T_map_obj[:3, :3] @ c + self.T_map_obj[:3, 3]


_TREES: dict = {}


def _tree(tpl: Template):
    from scipy.spatial import cKDTree

    key = (tpl.category, len(tpl.points))
    if key not in _TREES:
        _TREES[key] = cKDTree(tpl.points)
    return _TREES[key]


@dataclass
class _FitCtx:
    P: np.ndarray  # (N, 3) object points, plane frame
    Nrm: np.ndarray  # (N, 3) their normals, plane frame
    oriented: bool  # normals oriented towards the camera
    tpl: Template
    view_g: np.ndarray | None
    obs_tree: object = None  # cKDTree of P
    rev_idx: np.ndarray | None = None  # template points used by the reverse term


def _params(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    S = np.array([math.exp(x[3]), math.exp(x[3]), math.exp(x[4])])
    return S, rot_z(x[2])[:3, :3], np.array([x[0], x[1], 0.0])


def _correspond(ctx: _FitCtx, x: np.ndarray, idx_pts: np.ndarray, max_corr: float, k: int = 10):
    """Observed point -> nearest normal-compatible template point (within ``max_corr``). The search and
    the normal test run in the template's canonical frame (distances there differ from the map's by
    the scale, close to 1); the residual geometry of the chosen pairs is exact."""
    S, R, t = _params(x)
    P = ctx.P[idx_pts]
    q = ((P - t) @ R) / S
    dd, ii = _tree(ctx.tpl).query(q, k=k, distance_upper_bound=max_corr / S.min())
    found = ii < len(ctx.tpl.points)
    ii = np.where(found, ii, 0)
    n_c = ctx.Nrm[idx_pts] @ R  # observed normals in the template's axes
    dots = np.einsum("nkj,nj->nk", ctx.tpl.normals[ii], n_c)
    compat = (dots > 0.3 if ctx.oriented else np.abs(dots) > 0.5) & found
    dd = np.where(compat, dd, np.inf)
    j = np.argmin(dd, axis=1)
    r = np.arange(len(P))
    ok = np.isfinite(dd[r, j])
    sel = ii[r, j][ok]
    M = ctx.tpl.points[sel]
    Wp = (M * S) @ R.T + t
    nw = (ctx.tpl.normals[sel] / S) @ R.T
    nw /= np.linalg.norm(nw, axis=1, keepdims=True)
    P = P[ok]
    d = np.linalg.norm(Wp - P, axis=1)
    keep = d < max_corr
    return P[keep], M[keep], Wp[keep], nw[keep], d[keep]


def _reverse(ctx: _FitCtx, x: np.ndarray, max_corr: float):
    """Template points facing the camera (back-face culling) -> nearest observed point (within
    ``max_corr``): penalises a template larger than what is seen (a box's top face overhanging the
    observed one), which the observed -> template direction cannot."""
    S, R, t = _params(x)
    M = ctx.tpl.points[ctx.rev_idx]
    nw = (ctx.tpl.normals[ctx.rev_idx] / S) @ R.T
    Wp = (M * S) @ R.T + t
    if ctx.view_g is not None:
        vis = np.einsum("nj,nj->n", nw, ctx.view_g - Wp) > 0
        M, Wp = M[vis], Wp[vis]
    d, jj = ctx.obs_tree.query(Wp, k=1, distance_upper_bound=max_corr)
    ok = np.isfinite(d)
    return ctx.P[jj[ok]], M[ok], Wp[ok]


def _jac(M: np.ndarray, Wp: np.ndarray, x: np.ndarray, S: np.ndarray, R: np.ndarray) -> np.ndarray:
    """dW/dx (N, 3, 5) of template points W = R diag(S) M + t for x = (tx, ty, yaw, log s, log s_z)."""
    RSm = Wp - np.array([x[0], x[1], 0.0])
    dth = np.stack([-RSm[:, 1], RSm[:, 0], np.zeros(len(RSm))], 1)
    da = (M * np.array([S[0], S[1], 0.0])) @ R.T
    db = (M * np.array([0.0, 0.0, S[2]])) @ R.T
    ex = np.broadcast_to(np.array([1.0, 0.0, 0.0]), Wp.shape)
    ey = np.broadcast_to(np.array([0.0, 1.0, 0.0]), Wp.shape)
    return np.stack([ex, ey, dth, da, db], 2)


def _start_xy(tpl: Template, yaw: float, c: np.ndarray, view_g: np.ndarray | None) -> np.ndarray:
    """Start translation for a yaw: the centroid of the template points visible from the camera
    (Open3D ``hidden_point_removal``) is put on the observed centroid ``c``; a partial view's centroid
    lies towards the camera, so the plain centroid would start the template too near."""
    import open3d as o3d

    R = rot_z(yaw)[:3, :3]
    sub = tpl.points[:: max(1, len(tpl.points) // 800)]
    Pt = sub @ R.T
    t = np.array([c[0], c[1], 0.0]) - np.array([*(R[:2, :2] @ np.asarray(tpl.bbox_centre[:2])), 0.0])
    if view_g is None:
        return t[:2]
    for _ in range(2):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(Pt + t))
        try:
            _, vis = pc.hidden_point_removal(view_g, 100.0 * float(np.linalg.norm(view_g - t)))
        except RuntimeError:
            break
        if len(vis) < 10:
            break
        m = Pt[np.asarray(vis)].mean(0)
        t = np.array([c[0] - m[0], c[1] - m[1], 0.0])
    return t[:2]


def _icp(
    ctx: _FitCtx,
    x0: np.ndarray,
    idx_pts: np.ndarray,
    iters: int,
    free: np.ndarray,
    prior_sigma: float = 0.3,
    sigma_m: float = 0.003,
    gate0: float = 0.03,
    reverse_w: float = 0.5,
    beta: float = 0.5,
) -> np.ndarray:
    """Gauss-Newton point-to-plane ICP on the free parameters of (tx, ty, yaw, log s, log s_z):
    observed -> template point-to-plane residuals (IRLS, Geman-McClure), a small point-to-point term
    (``beta``), a template -> observed point-to-point term (``reverse_w``) and a weak scale prior."""
    x = x0.astype(float).copy()
    fi = np.flatnonzero(free)
    for it in range(iters):
        gate = gate0 if it < iters // 3 else (max(0.015, gate0 / 2) if it < 2 * iters // 3 else 0.01)
        P, M, Wp, nw, _ = _correspond(ctx, x, idx_pts, gate)
        if len(P) < 10:
            break
        S, R, _ = _params(x)
        r_pl = np.einsum("nj,nj->n", nw, Wp - P)
        w = 1.0 / (1.0 + (r_pl / sigma_m) ** 2) ** 2 / len(P)  # Geman-McClure IRLS weights, mean over points
        D = _jac(M, Wp, x, S, R)
        J = np.einsum("nj,njk->nk", nw, D)
        H = (J * w[:, None]).T @ J
        g = (J * w[:, None]).T @ r_pl
        e = Wp - P
        H += beta * np.einsum("njk,njl->kl", D * w[:, None, None], D)
        g += beta * np.einsum("njk,nj->k", D * w[:, None, None], e)
        if reverse_w > 0 and ctx.rev_idx is not None:
            Pr, Mr, Wr = _reverse(ctx, x, min(gate, 0.015))
            if len(Pr) >= 10:
                er = Wr - Pr
                dn = np.linalg.norm(er, axis=1)
                wr = reverse_w / (1.0 + (dn / sigma_m) ** 2) ** 2 / len(Pr)
                Dr = _jac(Mr, Wr, x, S, R)
                H += np.einsum("njk,njl->kl", Dr * wr[:, None, None], Dr)
                g += np.einsum("njk,nj->k", Dr * wr[:, None, None], er)
        lam = (0.002 / prior_sigma) ** 2  # weak prior on the scale around the template's size
        H[3, 3] += lam
        H[4, 4] += lam
        g[3] += lam * x[3]
        g[4] += lam * x[4]
        Hf = H[np.ix_(fi, fi)]
        Hf = Hf + 1e-6 * np.diag(np.diag(Hf)) + 1e-12 * np.eye(len(fi))
        step = -np.linalg.solve(Hf, g[fi])
        big = np.abs(step) > 0.3
        step[big] = np.sign(step[big]) * 0.3
        x[fi] += step
        x[3:] = np.clip(x[3:], math.log(0.6), math.log(1.6))
        if it > iters // 2 and np.abs(step).max() < 2e-5:
            break
    return x


def _evaluate(
    ctx: _FitCtx, x: np.ndarray, tau: float = 0.01, trunc: float = 0.03
) -> tuple[float, float, float]:
    """(fitness: fraction of observed points with a compatible template point within ``tau``, rmse of
    those, mean distance truncated at ``trunc`` over all points). The truncated mean is what tells a
    mug's yaw apart: its few handle points lie centimetres from a template turned the wrong way."""
    *_, d = _correspond(ctx, x, np.arange(len(ctx.P)), trunc)
    n = max(1, len(ctx.P))
    inl = d < tau
    fitness = int(inl.sum()) / n
    rmse = float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else tau
    tmean = (float(np.minimum(d, trunc).sum()) + trunc * (n - len(d))) / n
    return fitness, rmse, tmean


def _coverage(ctx: _FitCtx, x: np.ndarray, tau: float = 0.01) -> float | None:
    """Fraction of the template points visible from the camera at pose x (Open3D
    ``hidden_point_removal``: self-occlusion included) that have an observed point within ``tau``."""
    import open3d as o3d

    if ctx.view_g is None:
        return None
    S, R, t = _params(x)
    W = (ctx.tpl.points[ctx.rev_idx] * S) @ R.T + t
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(W))
    try:
        _, vis = pc.hidden_point_removal(ctx.view_g, 100.0 * float(np.linalg.norm(ctx.view_g - t)))
    except RuntimeError:
        return None
    vis = np.asarray(vis)
    if len(vis) == 0:
        return 0.0
    d, _ = ctx.obs_tree.query(W[vis], k=1, distance_upper_bound=tau)
    return float(np.isfinite(d).mean())


def _free_space(tpl: Template, T_map_obj: np.ndarray, scale, fs, margin_m: float = 0.012) -> float:
    """Fraction of the template's points that project onto valid pixels observed *behind* them."""
    depth, intr, T_map_cam = fs
    P = (tpl.points * np.asarray(scale)) @ T_map_obj[:3, :3].T + T_map_obj[:3, 3]
    Pc = (P - T_map_cam[:3, 3]) @ T_map_cam[:3, :3]
    z = Pc[:, 2]
    ok = z > 0.05
    u = np.round(Pc[ok, 0] / z[ok] * intr.fx + intr.cx).astype(int)
    v = np.round(Pc[ok, 1] / z[ok] * intr.fy + intr.cy).astype(int)
    inb = (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    if not inb.any():
        return 0.0
    dz = depth[v[inb], u[inb]]
    zz = z[ok][inb]
    seen = dz > 0
    if not seen.any():
        return 0.0
    return float(((dz > zz + margin_m) & seen).sum() / seen.sum())


def _fit(
    P_obj_map: np.ndarray,
    tpl: Template,
    plane: np.ndarray,
    viewpoint,
    fs,
    n_yaw_starts: int,
    estimate_size: bool,
    max_points: int,
    seed: int,
    tie_cost: float = 0.03,
    hop_below: float = 0.9,
) -> PoseEstimate:
    import open3d as o3d
    from scipy.spatial import cKDTree

    t0 = time.perf_counter()
    Tg = plane_frame(plane, P_obj_map.mean(0))
    Rg, og = Tg[:3, :3], Tg[:3, 3]
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P_obj_map))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.012, max_nn=24))
    oriented = viewpoint is not None
    if oriented:
        pc.orient_normals_towards_camera_location(np.asarray(viewpoint, float))
    P = (P_obj_map - og) @ Rg
    Ng = np.asarray(pc.normals) @ Rg
    view_g = None if viewpoint is None else (np.asarray(viewpoint, float) - og) @ Rg
    rev_idx = np.arange(0, len(tpl.points), max(1, len(tpl.points) // 800))
    ctx = _FitCtx(P, Ng, oriented, tpl, view_g, cKDTree(P), rev_idx)
    rng = np.random.default_rng(seed)
    sym = tpl.symmetry
    if sym.kind == "continuous":
        yaws = [0.0]
    else:
        n = max(2, round(n_yaw_starts * sym.period_rad / (2 * math.pi)))
        yaws = [sym.period_rad * k / n for k in range(n)]
    c = P.mean(0)
    free = np.array([True, True, sym.kind != "continuous", estimate_size, estimate_size])
    idx_all = (
        np.arange(len(P)) if len(P) <= max_points else np.sort(rng.choice(len(P), max_points, replace=False))
    )
    idx_coarse = idx_all if len(idx_all) <= 300 else np.sort(rng.choice(idx_all, 300, replace=False))
    gate0 = max(0.03, 0.35 * tpl.radius_xy)
    coarse = []
    for yaw in yaws:
        x0 = np.array([*_start_xy(tpl, yaw, c, view_g), yaw, 0.0, 0.0])
        x = _icp(ctx, x0, idx_coarse, 10, free, gate0=gate0)
        f, e, tm = _evaluate(ctx, x)
        coarse.append((1.0 - f + tm / 0.005, x))
    coarse.sort(key=lambda t: t[0])
    n_ref = 1 if sym.kind == "continuous" else min(3, len(coarse))
    refine = [x for _, x in coarse[:n_ref]]
    yaw_away = None
    if sym.kind == "none" and view_g is not None:
        # the yaw that turns the template's +x feature (a mug's handle) straight away from the camera:
        # the tie-break when that feature is not seen (the middle of the arc where it would be hidden)
        dv = c[:2] - view_g[:2]
        yaw_away = math.atan2(dv[1], dv[0])
        x0 = np.array([*_start_xy(tpl, yaw_away, c, view_g), yaw_away, 0.0, 0.0])
        refine.append(_icp(ctx, x0, idx_coarse, 10, free, gate0=gate0))

    def final(x0, gate):
        x = _icp(ctx, x0, idx_all, 30, free, gate0=gate)
        f, e, tm = _evaluate(ctx, x)
        cov = _coverage(ctx, x)
        T = Tg @ _pose_G(x)
        scale = (math.exp(x[3]), math.exp(x[3]), math.exp(x[4]))
        fsv = _free_space(tpl, T, scale, fs) if fs is not None else None
        cost = (
            (1.0 - f)
            + tm / 0.005
            + (0.5 * (1.0 - cov) if cov is not None else 0.0)
            + (2.0 * fsv if fsv is not None else 0.0)
        )
        return (cost, x, f, e, fsv, T, scale)

    finals = sorted((final(x, 0.02) for x in refine), key=lambda t: t[0])
    if finals[0][2] < hop_below:
        # a poor fit (thin-walled boxes get stuck a few degrees off): hop from the best in yaw and x/y
        x_b = finals[0][1]
        hops = [(0, 0, d) for d in (-0.15, 0.15)] if sym.kind != "continuous" else []
        hops += [(dx, dy, 0.0) for dx, dy in ((0.02, 0), (-0.02, 0), (0, 0.02), (0, -0.02))]
        for dx, dy, dyaw in hops:
            x0 = x_b + np.array([dx, dy, dyaw, 0.0, 0.0])
            x0[3:] = 0.0
            finals.append(final(x0, 0.03))
        finals.sort(key=lambda t: t[0])
    if yaw_away is not None:
        ties = [fx for fx in finals if fx[0] <= finals[0][0] + tie_cost]
        finals = sorted(ties, key=lambda fx: abs(math.remainder(fx[1][2] - yaw_away, 2 * math.pi))) + [
            fx for fx in finals if fx[0] > finals[0][0] + tie_cost
        ]
    _, x, f, e, fsv, T, scale = finals[0]
    if sym.kind != "none":  # report the canonical member of the symmetry class
        x = x.copy()
        x[2] = sym.canonical_yaw(x[2])  # a turn about the object's own axis leaves a symmetric shape as it is
        T = Tg @ _pose_G(x)
    size = tuple(float(s * v) for s, v in zip(scale, tpl.size, strict=True))
    return PoseEstimate(
        tpl.category,
        T,
        size,
        float(f),
        float(e),
        sym,
        len(P),
        plane,
        fsv,
        scale,
        time.perf_counter() - t0,
        [(sym.canonical_yaw(fx[1][2]), float(fx[0])) for fx in finals],
    )


def _pose_G(x: np.ndarray) -> np.ndarray:
    """``T_G_obj`` of the plane-frame parameters (x, y, yaw, ...)."""
    return pose(x[0], x[1], 0.0, x[2])


def estimate_pose(
    points_map=None,
    category: str | None = None,
    *,
    depth=None,
    intrinsics=None,
    T_map_cam=None,
    mask=None,
    plane=None,
    table_normal=None,
    viewpoint=None,
    n_yaw_starts: int = 12,
    estimate_size: bool = True,
    clearance_m: float = 0.005,
    dbscan_eps_m: float = 0.015,
    voxel_m: float = 0.003,
    max_points: int = 1500,
    min_points: int = 30,
    seed: int = 0,
) -> PoseEstimate:
    """Pose and size of one upright table-top object of ``category``.

    Either ``points_map`` ((N, 3) map-frame points of a crop around the object, table included unless
    ``plane``/``table_normal`` is given), or ``depth`` (H, W) float metres + ``intrinsics`` +
    ``T_map_cam`` + ``mask`` (H, W) bool of the object (``mask=None``: the ``segment_tabletop`` cluster
    nearest the image centre; without ``plane`` the support is fitted in a ring around the mask).
    ``plane``: (a, b, c, d) of the support in the map frame; ``table_normal``: its normal only (the
    support height is then the lowest 1 % of the points). ``viewpoint``: the camera centre in the map
    frame (orients normals, drives the visibility terms; taken from ``T_map_cam`` with depth input; a
    depth input also enables the free-space check). ``n_yaw_starts`` per full turn (fewer for discrete
    symmetry, one for continuous). Raises ``PoseError`` naming the cause: empty crop, too few points,
    no support plane, shapes that do not match.
    """
    if category is None:
        raise PoseError("category missing: pass one of the template categories (templates.CATEGORIES)")
    tpl = get_template(category)
    fs = None
    if points_map is None:
        if depth is None:
            raise PoseError(
                "nothing to estimate from: pass points_map, or depth + intrinsics + T_map_cam (+ mask)"
            )
        d, intr, T = _check_depth_inputs(depth, intrinsics, T_map_cam)
        if mask is None:
            scene = segment_tabletop(d, intr, T, plane=plane, seed=seed)
            if not scene.clusters:
                raise PoseError("no table-top object found in the depth image (plane + DBSCAN); pass a mask")
            c0 = np.array([intr.cx, intr.cy])
            mask = min(
                scene.clusters, key=lambda c: float(np.linalg.norm(np.argwhere(c.mask).mean(0)[::-1] - c0))
            ).mask
            plane = scene.plane if plane is None else plane
        m = np.asarray(mask, bool)
        if m.shape != d.shape:
            raise PoseError(
                f"mask has shape {m.shape}, the depth {d.shape}: pass an (H, W) bool mask of the object"
            )
        if not (m & (d > 0)).any():
            raise PoseError(
                f"empty crop: the mask has {int(m.sum())} pixels and none with valid depth "
                "(a transparent object? complete the depth first, depth_completion.ShapePriorCompleter)"
            )
        P_obj, _ = backproject(d, intr, T, m)
        if plane is None and table_normal is None:
            import cv2

            ring = cv2.dilate(m.astype(np.uint8), np.ones((61, 61), np.uint8)).astype(bool) & ~m
            P_ring, _ = backproject(d, intr, T, ring)
            plane, _ = fit_support_plane(
                P_ring, min_inliers=50, min_fraction=0.2, prefer="largest", seed=seed
            )
        points = P_obj
        viewpoint = T[:3, 3] if viewpoint is None else viewpoint
        fs = (d, intr, T)
    else:
        points = _as_points(points_map)
    if len(points) < min_points:
        raise PoseError(
            f"too few points: {len(points)} valid object points (need {min_points}); move closer, "
            "enlarge the crop or complete the depth first"
        )
    if plane is not None:
        plane = _check_plane(plane)
    elif table_normal is not None:
        n = _unit(table_normal)
        n = -n if n[2] < 0 else n
        hmin = np.percentile(points @ n, 1.0)
        plane = np.array([*n, -hmin])
    else:
        plane, _ = fit_support_plane(points, prefer="largest", seed=seed)
    h = points @ plane[:3] + plane[3]
    obj = points[(h > clearance_m) & (h < 1.0)]
    if len(obj) < min_points:
        raise PoseError(
            f"too few points above the support plane: {len(obj)} of {len(points)} (need {min_points}); "
            "is the crop on the object, and the plane its support?"
        )
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(obj))
    if voxel_m > 0:
        pc = pc.voxel_down_sample(voxel_m)
    obj = np.asarray(pc.points)
    labels = np.asarray(pc.cluster_dbscan(eps=dbscan_eps_m, min_points=5))
    if (labels >= 0).any():  # the largest cluster is the object (drops stray points and neighbours)
        k = np.bincount(labels[labels >= 0]).argmax()
        obj = obj[labels == k]
    if len(obj) < min_points:
        raise PoseError(f"too few points in the object cluster: {len(obj)} (need {min_points})")
    est = _fit(obj, tpl, plane, viewpoint, fs, n_yaw_starts, estimate_size, max_points, seed)
    if estimate_size and category in GENERIC:
        # a stand-in template's proportions are not the object's, and its scale's prior pulls the
        # height toward the stand-in's (a 5.5 cm toy car fitted 8.9 cm tall to the 10 cm toy box: dev
        # tidy-up room 504, and the car's template, scaled by all three, came out too wide for the
        # hand); the seen top above the support is the height
        top = float(np.percentile(obj @ plane[:3] + plane[3], 99.5))
        est = dataclasses.replace(est, size=(est.size[0], est.size[1], top),
                                  scale=(est.scale[0], est.scale[1], top / tpl.size[2]))
    return est


__all__ = [
    "PoseError",
    "PoseEstimate",
    "TabletopCluster",
    "TabletopScene",
    "backproject",
    "estimate_pose",
    "fit_support_plane",
    "height_above_plane",
    "plane_frame",
    "segment_tabletop",
]
