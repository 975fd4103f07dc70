"""Category shape templates for depth-only pose and size estimation, and for shape-prior depth completion.

One template per category of the TaMMa room: ``cup``, ``mug`` (with a handle on +x), ``bottle``,
``plate``, ``bowl``, ``basket``, ``pot`` (two side handles on the x axis), ``cube``, ``sponge``, ``toy``.
Each is a parametric shape (surfaces of revolution from an (r, z) profile, and boxes) in the object
frame of the simulator: origin at the centre of the bottom face, z up. From it come a triangle mesh (for
ray casting) and a point set with outward normals sampled uniformly by area (for ICP), points inside
another part of the same shape removed.

Where the dimensions come from: each category's typical *train-split* instance of the object
families (``objects.family_templates.TRAIN_MEANS``, shipped as package data: every parameter at the
middle of its train band), never the simulator's catalogue and never a test instance. A cup is
tapered as the family's are; ``toy`` has no shape common to its kinds (duck, car, robot) and is a
box of their mean extents. The shape is a category mean: a test instance differs in its proportions
(a bottle's shoulder and neck, a mug's handle), and the size of an observed object is *estimated*
(a scale fitted by ICP, see ``pose.py``), never copied from here. A real deployment would use
category-mean CAD models (e.g. from ShapeNet / NOCS categories) in the same place.

Symmetry about the object's z axis (``Symmetry``): continuous for cup, bottle, plate and bowl;
4-fold (90 deg) for the cube; 2-fold (180 deg) for pot, basket, sponge and the generic toy box; none
for the mug (its handle breaks it; with the handle hidden the yaw is ambiguous in practice).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache

import numpy as np

from tamma_lerobot.vocabulary import CATEGORIES  # re-exported: every category has a template


class TemplateError(ValueError):
    """Unknown category or a bad template request; the message names the fix."""


@dataclass(frozen=True)
class Symmetry:
    """Rotational symmetry about the object's z axis: ``continuous``, ``discrete`` (``order``-fold) or
    ``none``."""

    kind: str
    order: int = 1

    def __post_init__(self):
        if self.kind not in ("continuous", "discrete", "none"):
            raise TemplateError(f"symmetry kind {self.kind!r}: use 'continuous', 'discrete' or 'none'")
        if self.kind == "discrete" and self.order < 2:
            raise TemplateError(f"a discrete symmetry needs order >= 2, got {self.order}")

    @property
    def period_rad(self) -> float:
        """Yaw period: 0 for continuous symmetry, 2 pi / order for discrete, 2 pi for none."""
        if self.kind == "continuous":
            return 0.0
        return 2 * math.pi / (self.order if self.kind == "discrete" else 1)

    def canonical_yaw(self, yaw: float) -> float:
        """``yaw`` reduced to [-period/2, period/2) (0 for continuous symmetry)."""
        p = self.period_rad
        if p == 0.0:
            return 0.0
        return float((yaw + p / 2) % p - p / 2)

    def yaw_error(self, yaw_a: float, yaw_b: float) -> float:
        """Smallest |yaw_a - yaw_b| modulo the symmetry (radians, 0 for continuous symmetry)."""
        p = self.period_rad
        if p == 0.0:
            return 0.0
        d = (yaw_a - yaw_b) % p
        return float(min(d, p - d))

    def describe(self) -> str:
        if self.kind == "continuous":
            return "continuous about z"
        if self.kind == "none":
            return "none"
        return f"{self.order}-fold about z ({360 / self.order:g} deg)"


SYMMETRY = {
    "cup": Symmetry("continuous"),
    "bottle": Symmetry("continuous"),
    "plate": Symmetry("continuous"),
    "bowl": Symmetry("continuous"),
    "cube": Symmetry("discrete", 4),
    "mug": Symmetry("none"),
    "pot": Symmetry("discrete", 2),
    "basket": Symmetry("discrete", 2),
    "sponge": Symmetry("discrete", 2),
    "toy": Symmetry("discrete", 2),
}
#: categories whose members share no shape, so their template is a stand-in (``toy``: a box of the
#: kinds' mean extents): a fit to it places the object but its score says nothing about whether the
#: object was found (dev rooms 0-5, 28 looks at toys: fits scoring 0.43-0.49 were 4-11 mm from the
#: truth, fits scoring above 0.8 up to 27 mm)
GENERIC = frozenset({"toy"})


# ---- parts ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Revolved:
    """A solid of revolution about z: ``profile`` is a closed polygon in (r, z) (r >= 0) traversed with
    the material on its left; the last point joins the first along the axis or directly."""

    profile: tuple

    def mesh(self, n_seg: int = 64) -> tuple[np.ndarray, np.ndarray]:
        prof = np.asarray(self.profile, float)
        phi = np.linspace(0.0, 2 * math.pi, n_seg, endpoint=False)
        c, s = np.cos(phi), np.sin(phi)
        P = len(prof)
        V = np.stack(
            [np.outer(prof[:, 0], c), np.outer(prof[:, 0], s), np.repeat(prof[:, 1:2], n_seg, 1)], -1
        )
        V = V.reshape(-1, 3)
        tris = []
        for i in range(P - 1):  # the closing edge (last -> first) lies on the axis or is covered by a disk
            for j in range(n_seg):
                a, b = i * n_seg + j, (i + 1) * n_seg + j
                cc, d = (i + 1) * n_seg + (j + 1) % n_seg, i * n_seg + (j + 1) % n_seg
                tris += [(a, cc, b), (a, d, cc)]  # this order gives outward normals (material on the left)
        return V, np.asarray(tris, np.int64)

    def contains(self, p: np.ndarray, eps: float = 1e-4) -> np.ndarray:
        """(N,) bool: strictly inside (farther than ``eps`` from the boundary is not checked: inside by
        the even-odd rule on the (r, z) polygon, shrunk by ``eps``)."""
        r = np.hypot(p[:, 0], p[:, 1])
        z = p[:, 2]
        return _inside_polygon(np.stack([r, z], 1), np.asarray(self.profile, float), eps)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the object frame: ``centre`` (x, y, z) and ``half`` extents."""

    centre: tuple
    half: tuple

    def mesh(self, n_seg: int = 0) -> tuple[np.ndarray, np.ndarray]:
        c, h = np.asarray(self.centre, float), np.asarray(self.half, float)
        corners = np.array([[(-1) ** (1 + (i >> a & 1)) for a in range(3)] for i in range(8)], float)
        V = c + corners * h
        # faces with outward normals (corner index bits: x = 1, y = 2, z = 4)
        quads = [(0, 4, 6, 2), (1, 3, 7, 5), (0, 1, 5, 4), (2, 6, 7, 3), (0, 2, 3, 1), (4, 5, 7, 6)]
        tris = []
        for a, b, cc, d in quads:
            tris += [(a, b, cc), (a, cc, d)]
        return V, np.asarray(tris, np.int64)

    def contains(self, p: np.ndarray, eps: float = 1e-4) -> np.ndarray:
        c, h = np.asarray(self.centre, float), np.asarray(self.half, float)
        return (np.abs(p - c) < h - eps).all(axis=1)


def _inside_polygon(q: np.ndarray, poly: np.ndarray, eps: float) -> np.ndarray:
    """Even-odd point-in-polygon for (N, 2) points, excluding an ``eps`` band at the boundary."""
    inside = np.zeros(len(q), bool)
    a = poly
    b = np.roll(poly, -1, axis=0)
    for (x0, y0), (x1, y1) in zip(a, b, strict=True):
        cond = (y0 > q[:, 1]) != (y1 > q[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x0 + (q[:, 1] - y0) * (x1 - x0) / (y1 - y0)
        inside ^= cond & (q[:, 0] < xc)
    if eps > 0:  # distance to the boundary segments
        d = np.full(len(q), np.inf)
        for p0, p1 in zip(a, b, strict=True):
            e = p1 - p0
            L = float(e @ e)
            t = np.clip(((q - p0) @ e) / L, 0, 1) if L > 0 else np.zeros(len(q))
            d = np.minimum(d, np.linalg.norm(q - (p0 + t[:, None] * e), axis=1))
        inside &= d > eps
    return inside


# ---- template ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Template:
    """A category's shape in its object frame (origin at the bottom centre, z up).

    ``points``/``normals`` (N, 3): surface samples with outward unit normals; ``vertices``/``triangles``:
    the mesh; ``size``: bounding box (x, y, z); ``bbox_centre``: centre of that box in the object frame
    (the mug's is shifted towards its handle); ``radius_xy``: largest horizontal distance from the z axis.
    """

    category: str
    parts: tuple
    points: np.ndarray = field(repr=False)
    normals: np.ndarray = field(repr=False)
    vertices: np.ndarray = field(repr=False)
    triangles: np.ndarray = field(repr=False)
    size: tuple
    bbox_centre: tuple
    symmetry: Symmetry
    source: str

    @property
    def radius_xy(self) -> float:
        return float(np.hypot(self.vertices[:, 0], self.vertices[:, 1]).max())

    def scaled(self, sx: float, sy: float, sz: float) -> tuple[np.ndarray, np.ndarray]:
        """Points and unit normals of the template scaled by (sx, sy, sz)."""
        S = np.array([sx, sy, sz], float)
        n = self.normals / S
        return self.points * S, n / np.linalg.norm(n, axis=1, keepdims=True)

    def contains(self, p: np.ndarray, eps: float = 1e-4) -> np.ndarray:
        p = np.atleast_2d(np.asarray(p, float))
        out = np.zeros(len(p), bool)
        for part in self.parts:
            out |= part.contains(p, eps)
        return out

    def open3d_mesh(self, scale=(1.0, 1.0, 1.0)):
        """An ``open3d.t.geometry.TriangleMesh`` (for ray casting), scaled."""
        import open3d as o3d

        V = (self.vertices * np.asarray(scale, float)).astype(np.float32)
        m = o3d.t.geometry.TriangleMesh()
        m.vertex.positions = o3d.core.Tensor(V)
        m.triangle.indices = o3d.core.Tensor(self.triangles.astype(np.int32))
        return m


def _cup_profile(r: float, h: float, wall: float, bottom: float) -> tuple:
    return ((0.0, 0.0), (r, 0.0), (r, h), (r - wall, h), (r - wall, bottom), (0.0, bottom))


def _dish_profile(r_base: float, r_rim: float, h: float, base: float, t: float) -> tuple:
    """Plate / bowl: a flat base disk and a conical wall of thickness t up to the rim."""
    return (
        (0.0, 0.0),
        (r_base, 0.0),
        (r_base + t / 2, base),
        (r_rim + t / 2, h),
        (r_rim - t / 2, h),
        (r_base - t / 2, base + 0.001),
        (0.0, base + 0.001),
    )


def _parts(category: str) -> tuple[tuple, str]:
    """Parts and a one-line source note per category: the train split's typical instance
    (``objects.family_templates.TRAIN_MEANS``, shipped with the package; never a test instance)."""
    from tamma_lerobot.objects.family_templates import BOTTLE_WALL_M, TRAIN_MEANS

    if category not in TRAIN_MEANS:
        raise TemplateError(f"unknown category {category!r}: use one of {', '.join(CATEGORIES)}")
    v = TRAIN_MEANS[category]
    cm = lambda x: f"{100 * x:.3g} cm"  # noqa: E731
    if category == "cup":  # tapered: the base's radius is the rim's / (1 + taper)
        r, h, w = v["rim_radius_m"], v["height_m"], v["wall_m"]
        rb = r / (1.0 + v["taper"])
        prof = ((0.0, 0.0), (rb, 0.0), (r, h), (r - w, h), (rb - w, 0.006), (0.0, 0.006))
        return (Revolved(prof),), f"train-family cup: rim r {cm(r)}, base r {cm(rb)}, h {cm(h)}"
    if category == "mug":
        r, h, w = v["radius_m"], v["height_m"], v["wall_m"]
        reach, t, hw = v["handle_reach_m"], v["handle_thickness_m"], 0.007
        z_lo, z_hi, x0 = v["handle_low"] * h, h - v["handle_top_below_rim_m"], r - 0.004
        return (
            Revolved(_cup_profile(r, h, w, 0.008)),
            Box((x0 + reach / 2, 0.0, z_lo), (reach / 2, hw, t / 2)),
            Box((x0 + reach / 2, 0.0, z_hi), (reach / 2, hw, t / 2)),
            Box((x0 + reach - t / 2, 0.0, (z_lo + z_hi) / 2), (t / 2, hw, (z_hi - z_lo) / 2 + t / 2)),
        ), f"train-family mug: r {cm(r)}, h {cm(h)}, {cm(reach)} C handle on +x"
    if category == "bottle":
        R, body_h, w, b = v["radius_m"], v["body_height_m"], BOTTLE_WALL_M, 0.004
        neck_r = v["neck_bore_m"] / 2 + w
        neck_z = body_h + v["shoulder_m"]
        H = neck_z + v["neck_length_m"]
        prof = ((0.0, 0.0), (R, 0.0), (R, body_h), (neck_r, neck_z), (neck_r, H), (neck_r - w, H),
                (neck_r - w, neck_z), (R - w, body_h), (R - w, b), (0.0, b))
        return (Revolved(prof),), (f"train-family bottle: r {cm(R)} body to {cm(body_h)}, neck r {cm(neck_r)}, "
                                   f"h {cm(H)}, open top")
    if category in ("plate", "bowl"):
        r, h = v["rim_radius_m"], v["height_m"]
        return (Revolved(_dish_profile(v["base_fraction"] * r, r, h, 0.005, v.get("wall_m", 0.004))),), (
            f"train-family {category}: rim r {cm(r)}, h {cm(h)}")
    if category == "pot":
        r, h, hl = v["radius_m"], v["height_m"], 0.035
        return (
            Revolved(_cup_profile(r, h, v["wall_m"], 0.006)),
            Box((r + hl / 2 - 0.003, 0.0, h - 0.015), (hl / 2, 0.025, 0.005)),
            Box((-(r + hl / 2 - 0.003), 0.0, h - 0.015), (hl / 2, 0.025, 0.005)),
        ), f"train-family pot: r {cm(r)}, h {cm(h)}, two side handles on x"
    if category == "basket":
        lx, ly, h, w, b = v["length_m"], v["width_m"], v["height_m"], v["wall_m"], 0.006
        hx, hy = lx / 2, ly / 2
        return (
            Box((0, 0, b / 2), (hx, hy, b / 2)),
            Box((hx - w / 2, 0, h / 2), (w / 2, hy, h / 2)),
            Box((-hx + w / 2, 0, h / 2), (w / 2, hy, h / 2)),
            Box((0, hy - w / 2, h / 2), (hx - w, w / 2, h / 2)),
            Box((0, -hy + w / 2, h / 2), (hx - w, w / 2, h / 2)),
        ), f"train-family basket: {cm(lx)} x {cm(ly)} x {cm(h)} open box"
    if category == "cube":
        e = float(np.mean(v["edge_m"]))
        return (Box((0, 0, e / 2), (e / 2, e / 2, e / 2)),), f"train-family cube: {cm(e)} edge"
    if category == "sponge":
        lx, ly, t = v["length_m"], v["width_m"], v["thickness_m"]
        return (Box((0, 0, t / 2), (lx / 2, ly / 2, t / 2)),), f"train-family sponge: {cm(lx)} x {cm(ly)} x {cm(t)} box"
    # toy: no common shape across the kinds (duck, car, robot): a box of their mean extents
    from tamma_lerobot.objects.family_templates import TOYS, fit_template

    sizes = [fit_template("toy", kind=k).size for k in TOYS]
    ext = np.mean([(max(s[0], s[1]), min(s[0], s[1]), s[2]) for s in sizes], 0)
    return (Box((0, 0, ext[2] / 2), (ext[0] / 2, ext[1] / 2, ext[2] / 2)),), (
        f"generic box {cm(ext[0])} x {cm(ext[1])} x {cm(ext[2])}: the mean extents of the train family's toy kinds")


def _sample(parts: tuple, meshes: list, spacing_m: float, max_points: int, rng: np.random.Generator):
    """Area-uniform surface samples of the union of ``parts`` with outward normals; points that fall
    strictly inside another part (overlaps) are dropped."""
    V = np.concatenate([m[0] for m in meshes])
    offs = np.cumsum([0] + [len(m[0]) for m in meshes])
    T = np.concatenate([m[1] + o for m, o in zip(meshes, offs[:-1], strict=True)])
    part_of = np.concatenate([np.full(len(m[1]), k) for k, m in enumerate(meshes)])
    a, b, c = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    cr = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cr, axis=1)
    keep = area > 1e-12
    a, b, c, cr, area, part_of = a[keep], b[keep], c[keep], cr[keep], area[keep], part_of[keep]
    n_tri = cr / (2 * area[:, None])
    n = int(min(max_points, max(500, area.sum() / spacing_m**2)))
    pick = rng.choice(len(area), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    P = a[pick] + u[:, None] * (b[pick] - a[pick]) + v[:, None] * (c[pick] - a[pick])
    N = n_tri[pick]
    drop = np.zeros(n, bool)
    for k, part in enumerate(parts):
        others = part_of[pick] != k
        drop |= others & part.contains(P, 2e-4)
    return P[~drop], N[~drop], V, T


@cache
def get_template(category: str, spacing_m: float = 0.003, max_points: int = 20000) -> Template:
    """The category's template (cached). ``spacing_m``: mean distance between surface samples."""
    parts, source = _parts(str(category))
    meshes = [p.mesh(64) for p in parts]
    P, N, V, T = _sample(parts, meshes, spacing_m, max_points, np.random.default_rng(0))
    lo, hi = V.min(0), V.max(0)
    return Template(
        category,
        parts,
        P,
        N,
        V,
        T,
        tuple(float(x) for x in hi - lo),
        tuple(float(x) for x in (hi + lo) / 2),
        SYMMETRY[category],
        source,
    )


__all__ = [
    "CATEGORIES",
    "GENERIC",
    "SYMMETRY",
    "Box",
    "Revolved",
    "Symmetry",
    "Template",
    "TemplateError",
    "get_template",
]
