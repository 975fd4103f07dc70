"""Depth completion for TaMMa's wrist depth: fill the holes of a D435-like depth image.

``DepthCompleter.complete(depth_m, rgb=None, mask=None, intrinsics=None, T_map_cam=None, category=None,
mask_kind="object") -> depth_m`` (float32 metres, 0 = no depth on input; the output has no holes where a
backend could fill them). Measured pixels are kept as they are unless a backend says otherwise.
Backends, honestly named:

- ``ClassicalCompleter``: fast (tens of ms) classical filling, two methods. ``stereo_scanline``
  (default): interpolation along the shorter row/column run across each hole, a step at a depth jump,
  and the D435's stereo shadow (background left of a nearer object) filled from the far side.
  ``ip_basic``: IP-Basic-style morphology (Ku et al., "In Defense of Classical Image Processing", 2018),
  which keeps the nearer surface and so puts the foreground into stereo shadows. Both are good on small
  sensor holes; neither can know the shape of an object whose depth is missing entirely (a glass
  bottle): it is filled from its surroundings.
- ``ShapePriorCompleter``: for a transparent/reflective object with a given ``mask`` and ``category``:
  the support plane by RANSAC around the mask, then the category template (``templates.py``) standing on
  the plane is fitted to the mask's silhouette (and to the few depth pixels that survive inside it) by
  Nelder-Mead over position, yaw and scale, and its ray-cast depth fills the mask; the rest of the image
  is classical. Without a plane or with too poor a fit it falls back to classical (``last_report``
  says why), or raises with ``on_failure="raise"``.
- ``DiffusionDepthCompleter``: a Marigold-style diffusion pipeline (``diffusers.MarigoldDepthPipeline``)
  loaded from a local directory only (``local_files_only``); its affine-invariant depth is aligned to
  the measured depth by least squares and fills the holes. No weights ship with this package.

``flood_fill_mask`` is a crude RGB region grower (a stand-in for a real segmenter on the simulator's
flat-coloured objects, used by the benchmark and tests); real masks come from the segmenter.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from pathlib import Path

import numpy as np

from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics
from tamma_lerobot.vocabulary import CATEGORIES


class DepthCompletionError(ValueError):
    """Bad input to a depth completer, or a backend that cannot run; the message names the fix."""


# ---- input checks ----------------------------------------------------------------------------
def check_depth(depth_m, *, rgb=None, mask=None, intrinsics=None, T_map_cam=None) -> np.ndarray:
    """``depth_m`` as a float32 (H, W) copy after checking every input; one-line errors otherwise.

    0 marks a hole. NaN/inf are rejected (mark holes with 0: ``np.nan_to_num(d, nan=0, posinf=0)``),
    and so are negative values, integer images (pass metres: uint16 millimetres / 1000), a depth with no
    valid pixel, and an rgb / mask / intrinsics / T_map_cam that does not match the depth.
    """
    if depth_m is None:
        raise DepthCompletionError("depth_m is None: pass an (H, W) float array of metres, 0 = no depth")
    d = np.asarray(depth_m)
    if d.ndim == 3 and d.shape[-1] == 1:
        d = d[..., 0]
    if d.ndim != 2 or min(d.shape) < 2:
        raise DepthCompletionError(f"depth_m has shape {d.shape}: pass an (H, W) image of metres")
    if not np.issubdtype(d.dtype, np.floating):
        raise DepthCompletionError(f"depth_m is {d.dtype}: pass float metres (uint16 millimetres / 1000.0)")
    bad = ~np.isfinite(d)
    if bad.any():
        raise DepthCompletionError(
            f"depth_m has {int(bad.sum())} NaN/inf pixels: mark holes with 0 "
            "(np.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0))"
        )
    if (d < 0).any():
        raise DepthCompletionError(
            f"depth_m has {int((d < 0).sum())} negative pixels: depth is metres >= 0, 0 = hole"
        )
    if not (d > 0).any():
        raise DepthCompletionError(
            "depth_m is all zero: nothing to complete from (check the depth stream, its unit and alignment)"
        )
    H, W = d.shape
    if rgb is not None:
        r = np.asarray(rgb)
        if r.shape[:2] != (H, W) or r.ndim != 3 or r.shape[2] != 3:
            raise DepthCompletionError(f"rgb has shape {r.shape}, expected ({H}, {W}, 3) like the depth")
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != (H, W):
            raise DepthCompletionError(f"mask has shape {m.shape}, expected ({H}, {W}) like the depth")
    if intrinsics is not None:
        if not isinstance(intrinsics, PinholeIntrinsics):
            raise DepthCompletionError(
                "intrinsics must be a PinholeIntrinsics (fx, fy, cx, cy, width, height)"
            )
        if (intrinsics.height, intrinsics.width) != (H, W):
            raise DepthCompletionError(
                f"intrinsics describe {intrinsics.height}x{intrinsics.width} but the depth is "
                f"{H}x{W}: scale the intrinsics with the image"
            )
    if T_map_cam is not None:
        T = np.asarray(T_map_cam, float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise DepthCompletionError(f"T_map_cam must be a finite 4x4 pose, got shape {T.shape}")
    return d.astype(np.float32, copy=True)


class DepthCompleter(ABC):
    """Fills the holes (0) of a metric depth image; see the module docstring for the backends."""

    name: str = "base"

    def __init__(self):
        self.last_report: dict = {}

    @abstractmethod
    def complete(
        self, depth_m, rgb=None, mask=None, intrinsics=None, T_map_cam=None, category=None, mask_kind="object"
    ) -> np.ndarray:
        """Completed depth (float32 metres, (H, W)). ``mask_kind``: ``"object"`` (the mask is the
        object's pixels) or ``"depth_hole"`` (a hole in the depth: the object's pixels and the sensor's
        dropout band around them; only a backend that fits the mask's outline uses it)."""


#: pixels a D435-like sensor loses on each side of a depth discontinuity (the simulated model's one
#: pixel either side, dilated by one: ``sim.arx5_desk.noise``'s ``edge_dilate_px``)
EDGE_BAND_PX = 2


# ---- classical ------------------------------------------------------------------------------
def _diamond(n: int) -> np.ndarray:
    r = n // 2
    y, x = np.ogrid[-r : r + 1, -r : r + 1]
    return (np.abs(x) + np.abs(y) <= r).astype(np.uint8)


class ClassicalCompleter(DepthCompleter):
    """Fast classical hole filling (milliseconds, no learning), two methods:

    - ``method="stereo_scanline"`` (default): each hole pixel is filled along the shorter of its row
      run and column run between the nearest valid pixels on either side: linear interpolation when the
      two sides agree (within max(2 cm, 3 %)), otherwise a step at the run's middle; a row run whose left
      side is farther than its right side by about the stereo-shadow width of the D435 (left imager,
      ``fx * baseline * (1/z_near - 1/z_far)`` pixels, ``stereo_baseline_m`` = 50 mm) is a shadow on the
      background: filled with the far side except the last ``edge_px`` pixels. Needs the intrinsics for
      fx (else ``fx_px``).
    - ``method="ip_basic"``: IP-Basic-style morphology (Ku et al., "In Defense of Classical Image
      Processing", 2018) on inverted depth, so that dilation keeps the *nearer* surface: a 5x5 diamond
      dilation, a 5x5 closing, 7x7 and 15x15 dilations for what is left, then the nearest valid pixel; a
      5x5 median and Gaussian blur of the filled pixels only. Near-preferring fills suit LiDAR but put
      the foreground into a stereo camera's shadows (measured worse on D435-like holes, see
      docs/benchmarks.md).

    Measured pixels are returned unchanged (``keep_measured=True``). Neither method can know the shape
    of an object whose depth is entirely missing: it is filled from its surroundings.
    """

    name = "classical"

    def __init__(
        self,
        method: str = "stereo_scanline",
        keep_measured: bool = True,
        fx_px: float = 615.0,
        stereo_baseline_m: float = 0.050,
        edge_px: int = 2,
        max_depth_m: float = 10.0,
    ):
        super().__init__()
        if method not in ("stereo_scanline", "ip_basic"):
            raise DepthCompletionError(f"method={method!r}: use 'stereo_scanline' or 'ip_basic'")
        self.method = method
        self.keep_measured = bool(keep_measured)
        self.fx_px = float(fx_px)
        self.stereo_baseline_m = float(stereo_baseline_m)
        self.edge_px = int(edge_px)
        self.max_depth_m = float(max_depth_m)

    def complete(
        self, depth_m, rgb=None, mask=None, intrinsics=None, T_map_cam=None, category=None, mask_kind="object"
    ) -> np.ndarray:
        t0 = time.perf_counter()
        d = check_depth(depth_m, rgb=rgb, mask=mask, intrinsics=intrinsics, T_map_cam=T_map_cam)
        if self.method == "ip_basic":
            out = fill_holes_ip_basic(d, self.max_depth_m)
        else:
            fx = intrinsics.fx if intrinsics is not None else self.fx_px
            out = fill_holes_scanline(d, fx, self.stereo_baseline_m, self.edge_px)
        if self.keep_measured:
            out = np.where(d > 0, d, out)
        self.last_report = {
            "backend": f"{self.name}/{self.method}",
            "holes": int((d <= 0).sum()),
            "time_s": time.perf_counter() - t0,
        }
        return out.astype(np.float32)


def fill_holes_ip_basic(d: np.ndarray, max_depth_m: float = 10.0, smooth: bool = True) -> np.ndarray:
    """IP-Basic-style fill of the zeros of ``d`` (float32 metres); see ``ClassicalCompleter``."""
    import cv2
    from scipy.ndimage import distance_transform_edt

    valid = d > 0
    inv = np.where(valid, max_depth_m - d, 0.0).astype(np.float32)
    x = cv2.dilate(inv, _diamond(5))
    x = cv2.morphologyEx(x, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    for k in (7, 15):
        empty = x < 0.1
        if not empty.any():
            break
        x = np.where(empty, cv2.dilate(x, np.ones((k, k), np.uint8)), x)
    empty = x < 0.1
    if empty.any():
        idx = distance_transform_edt(empty, return_distances=False, return_indices=True)
        x = x[idx[0], idx[1]]
    if smooth:
        filled = ~valid
        x = np.where(filled, cv2.medianBlur(x, 5), x)
        x = np.where(filled, cv2.GaussianBlur(x, (5, 5), 0), x)
    return np.where(x > 0, max_depth_m - x, 0.0).astype(np.float32)


def _runs(d: np.ndarray):
    """For each pixel along rows: value before (A) and after (B) its hole run, the fraction t along the
    run, the run length n (huge when a side is missing), has-sides flags and the distance to B."""
    H, W = d.shape
    valid = d > 0
    idx = np.broadcast_to(np.arange(W), (H, W))
    left = np.maximum.accumulate(np.where(valid, idx, -1), axis=1)
    right = np.minimum.accumulate(np.where(valid, idx, W)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(H)[:, None]
    has_a, has_b = left >= 0, right < W
    A = np.where(has_a, d[rows, np.clip(left, 0, W - 1)], 0.0)
    B = np.where(has_b, d[rows, np.clip(right, 0, W - 1)], 0.0)
    n = np.where(has_a & has_b, right - left, 1 << 30)
    t = np.clip((idx - left) / np.maximum(right - left, 1), 0.0, 1.0)
    return A, B, t, n, has_a, has_b, right - idx


def _run_rule(A, B, t, has_a, has_b, to_b=None, edge_px: int = 2):
    smooth = np.abs(A - B) <= np.maximum(0.02, 0.03 * np.maximum(A, B))
    step = np.where(t < 0.5, A, B)
    if to_b is not None:  # row runs: far on the left, near on the right -> the far side up to the edge
        step = np.where(A > B, np.where(to_b <= edge_px, B, A), step)
    out = np.where(smooth, A + t * (B - A), step)
    return np.where(has_a & has_b, out, np.where(has_a, A, np.where(has_b, B, 0.0)))


def fill_holes_scanline(
    d: np.ndarray, fx_px: float = 615.0, baseline_m: float = 0.05, edge_px: int = 2
) -> np.ndarray:
    """Stereo-aware scan-line fill of the zeros of ``d`` (float32 metres); see ``ClassicalCompleter``."""
    d = d.astype(np.float32)
    A, B, t, n, ha, hb, to_b = _runs(d)
    U, D, tv, nv, hu, hd, _ = (x.T for x in _runs(np.ascontiguousarray(d.T)))
    h = _run_rule(A, B, t, ha, hb, to_b, edge_px)
    v = _run_rule(U, D, tv, hu, hd)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = fx_px * baseline_m * (1.0 / np.where(B > 0, B, np.inf) - 1.0 / np.where(A > 0, A, np.inf))
    shadow = ha & hb & (A > B + np.maximum(0.02, 0.03 * A)) & (n <= w + 4 * edge_px)
    out = np.where(shadow | (n <= nv), h, v)
    out = np.where(d > 0, d, out).astype(np.float32)
    if (out <= 0).any():  # rows and columns without any valid pixel: nearest valid
        from scipy.ndimage import distance_transform_edt

        idx = distance_transform_edt(out <= 0, return_distances=False, return_indices=True)
        out = out[idx[0], idx[1]]
    return out


def fill_holes_classical(d: np.ndarray, fx_px: float = 615.0) -> np.ndarray:
    """The default classical fill (stereo scan-line)."""
    return fill_holes_scanline(np.asarray(d, np.float32), fx_px)


# ---- RGB flood fill (segmenter stand-in) ------------------------------------------------------
def flood_fill_mask(rgb, seed_uv, hue_tol: float = 10.0, max_fraction: float = 0.25) -> np.ndarray:
    """(H, W) bool region of the colour at pixel ``seed_uv`` = (u, v), connected to it, closed and
    hole-filled. A chromatic seed takes the pixels of its hue (within ``hue_tol`` of OpenCV's 0-180 hue
    scale, saturation at least half the seed's: shading changes brightness, not hue); an achromatic seed
    (white, grey) takes the unsaturated pixels. A crude segmenter for the simulator's flat-coloured
    objects, a stand-in for the real one (it fails on objects coloured like their background). Raises
    when the region spreads over more than ``max_fraction`` of the image."""
    import cv2
    from scipy.ndimage import binary_fill_holes

    img = np.ascontiguousarray(np.asarray(rgb, np.uint8))
    if img.ndim != 3 or img.shape[2] != 3:
        raise DepthCompletionError(f"rgb has shape {img.shape}: pass (H, W, 3) uint8")
    H, W = img.shape[:2]
    u, v = round(float(seed_uv[0])), round(float(seed_uv[1]))
    if not (0 <= u < W and 0 <= v < H):
        raise DepthCompletionError(f"seed pixel {tuple(seed_uv)} lies outside the {W}x{H} image")
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV).astype(np.float32)
    win = hsv[max(0, v - 2) : v + 3, max(0, u - 2) : u + 3].reshape(-1, 3)
    s0 = float(np.median(win[:, 1]))
    if s0 >= 60:
        ang = win[:, 0] * (np.pi / 90.0)
        h0 = float(np.angle(np.exp(1j * ang).mean())) * 90.0 / np.pi % 180.0
        dh = np.abs(hsv[..., 0] - h0)
        dh = np.minimum(dh, 180.0 - dh)
        cand = (dh < hue_tol) & (hsv[..., 1] > 0.5 * s0) & (hsv[..., 2] > 25)
    else:
        cand = (hsv[..., 1] < 60) & (np.abs(hsv[..., 2] - float(np.median(win[:, 2]))) < 90)
    cand = cv2.morphologyEx(cand.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    cand[v, u] = 1
    _, lab_cc = cv2.connectedComponents(cand, connectivity=4)
    mask = lab_cc == lab_cc[v, u]
    mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)).astype(bool)
    mask = binary_fill_holes(mask)
    if mask.mean() > max_fraction:
        raise DepthCompletionError(
            f"colour region from {tuple(seed_uv)} spreads over {mask.mean():.0%} of the image "
            "(object coloured like its background?): use a segmenter"
        )
    return mask


# ---- shape prior ----------------------------------------------------------------------------
def _rays(intr: PinholeIntrinsics, v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Camera-frame ray directions (x, y, 1) of pixels (v, u): ``t`` along them is the z-depth."""
    return np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones(len(u))], 1)


class ShapePriorCompleter(DepthCompleter):
    """Mask-guided completion with a category shape prior (for transparent/reflective objects).

    Needs ``mask`` (the object's pixels), ``intrinsics`` and ``category``; ``T_map_cam`` adds the
    gravity prior (the support plane's normal within 20 deg of the map's +z). Steps: classical fill of
    the whole image; a support plane by RANSAC on the valid pixels in a ring around the mask; the
    category template standing upright on that plane, its position on the plane, yaw (unless
    rotationally symmetric) and scale (s, s, s_z) fitted by Nelder-Mead to maximise the silhouette IoU
    with the mask (ray casting with Open3D at every ``stride``-th pixel) and to match the depth of valid
    pixels inside the mask; the template's ray-cast depth then fills the mask's holes. Measured pixels
    inside the mask are kept (``keep_measured``). ``last_report`` holds the silhouette IoU, the fitted
    parameters (plane frame), the template's pose ``T_cam_obj`` / ``T_map_obj`` and its estimated size.

    Falls back to the classical fill inside the mask (``on_failure="classical"``, the default; the
    reason is in ``last_report["fallback"]``) when there is no plane, no category/mask/intrinsics, or
    the best IoU is below ``min_iou``; ``on_failure="raise"`` raises ``DepthCompletionError`` instead.
    """

    name = "shape_prior"

    def __init__(
        self,
        stride: int = 2,
        min_iou: float = 0.5,
        keep_measured: bool = True,
        on_failure: str = "classical",
        max_evals: int = 160,
        n_yaw_starts: int = 4,
        edge_band_px: int = EDGE_BAND_PX,
        stereo_baseline_m: float = 0.05,
    ):
        super().__init__()
        if on_failure not in ("classical", "raise"):
            raise DepthCompletionError(f"on_failure={on_failure!r}: use 'classical' or 'raise'")
        if edge_band_px < 0 or stereo_baseline_m < 0:
            raise DepthCompletionError(f"edge_band_px={edge_band_px}, stereo_baseline_m={stereo_baseline_m}: "
                                       "both must be >= 0 (0 turns that correction off)")
        self.edge_band_px = int(edge_band_px)
        self.stereo_baseline_m = float(stereo_baseline_m)
        self.stride = int(stride)
        self.min_iou = float(min_iou)
        self.keep_measured = bool(keep_measured)
        self.on_failure = on_failure
        self.max_evals = int(max_evals)
        self.n_yaw_starts = int(n_yaw_starts)
        self.classical = ClassicalCompleter()
        self._scenes: dict = {}

    def _scene(self, category: str):
        import open3d as o3d

        from tamma_lerobot.perception.templates import get_template

        if category not in self._scenes:
            tpl = get_template(category)
            sc = o3d.t.geometry.RaycastingScene()
            sc.add_triangles(tpl.open3d_mesh())
            self._scenes[category] = (tpl, sc)
        return self._scenes[category]

    def _fail(self, reason: str, out: np.ndarray, report: dict) -> np.ndarray:
        if self.on_failure == "raise":
            raise DepthCompletionError(f"shape-prior completion failed: {reason}")
        report["fallback"] = reason
        self.last_report = report
        return out

    def complete(
        self, depth_m, rgb=None, mask=None, intrinsics=None, T_map_cam=None, category=None, mask_kind="object"
    ) -> np.ndarray:
        import cv2

        t0 = time.perf_counter()
        d = check_depth(depth_m, rgb=rgb, mask=mask, intrinsics=intrinsics, T_map_cam=T_map_cam)
        out = self.classical.complete(d, intrinsics=intrinsics)
        report = {"backend": self.name, "category": category}
        if mask is None or category is None or intrinsics is None:
            missing = [
                n
                for n, v in (("mask", mask), ("category", category), ("intrinsics", intrinsics))
                if v is None
            ]
            return self._fail(
                f"{', '.join(missing)} not given (the shape prior needs the object's mask, its "
                "category and the intrinsics)",
                out,
                report,
            )
        if category not in CATEGORIES:
            raise DepthCompletionError(f"unknown category {category!r}: use one of {', '.join(CATEGORIES)}")
        m = np.asarray(mask, bool)
        if m.sum() < 20:
            return self._fail(f"the mask has {int(m.sum())} pixels (need 20)", out, report)
        # ---- support plane, camera frame
        from tamma_lerobot.perception.pose import PoseError, backproject, fit_support_plane

        ring = cv2.dilate(m.astype(np.uint8), np.ones((41, 41), np.uint8)).astype(bool) & ~m
        ring = (
            cv2.dilate(m.astype(np.uint8), np.ones((81, 81), np.uint8)).astype(bool) & ~m
            if (ring & (d > 0)).sum() < 300
            else ring
        )
        Pr, _ = backproject(d, intrinsics, None, ring)
        if T_map_cam is not None:
            up = np.asarray(T_map_cam, float)[:3, :3].T @ np.array([0.0, 0.0, 1.0])
            tilt = 20.0
        else:
            up, tilt = np.array([0.0, -1.0, 0.0]), 80.0  # camera y points down: "up" is roughly -y
        try:
            plane, _ = fit_support_plane(
                Pr, up=up, max_tilt_deg=tilt, min_inliers=100, min_fraction=0.2, prefer="largest"
            )
        except PoseError as e:
            return self._fail(f"no support plane around the mask ({e})", out, report)
        if plane[3] < 0:  # the camera must lie on the plane's upper side
            return self._fail("the support plane's upper side faces away from the camera", out, report)
        if mask_kind not in ("object", "depth_hole"):
            raise DepthCompletionError(f"mask_kind={mask_kind!r}: use 'object' or 'depth_hole'")
        sil = self._hole_silhouette(m, d, intrinsics, plane) if mask_kind == "depth_hole" else m
        report["silhouette_px"] = int(sil.sum())
        if sil.sum() < 20:
            return self._fail(f"the depth hole leaves {int(sil.sum())} pixels once its dropout band is taken off "
                              "(need 20): too small or too far to complete", out, report)
        fit = self._fit(d, sil, intrinsics, plane, category)
        report.update({k: fit[k] for k in ("iou", "params", "n_evals")})
        report["plane_cam"] = plane
        if fit["iou"] < self.min_iou:
            return self._fail(f"best silhouette IoU {fit['iou']:.2f} < min_iou {self.min_iou}", out, report)
        v, u = np.nonzero(m)
        z = self._render(fit["x"], fit["ctx"], v, u)
        hit = np.isfinite(z)
        fill = out.copy()
        fill[v[hit], u[hit]] = z[hit]
        if self.keep_measured:
            fill = np.where(d > 0, d, fill)
        report["filled_by_prior"] = int(hit.sum())
        prior = np.zeros(m.shape, bool)  # the pixels the template's surface filled (the rest: classical fill)
        prior[v[hit], u[hit]] = True
        report["prior_mask"] = prior
        # the fitted template's pose and size (origin at its bottom centre, z up), camera / map frame
        x = fit["x"]
        T_go = np.eye(4)
        T_go[:3, :3] = np.array(
            [[math.cos(x[2]), -math.sin(x[2]), 0], [math.sin(x[2]), math.cos(x[2]), 0], [0, 0, 1]]
        )
        T_go[:3, 3] = [x[0], x[1], 0.0]
        report["T_cam_obj"] = fit["ctx"]["Tcg"] @ T_go
        if T_map_cam is not None:
            report["T_map_obj"] = np.asarray(T_map_cam, float) @ report["T_cam_obj"]
        tpl = fit["ctx"]["tpl"]
        report["size"] = tuple(
            float(v * s)
            for v, s in zip(tpl.size, (math.exp(x[3]), math.exp(x[3]), math.exp(x[4])), strict=True)
        )
        report["time_s"] = time.perf_counter() - t0
        self.last_report = report
        return fill.astype(np.float32)

    def _hole_silhouette(self, m: np.ndarray, d: np.ndarray, intr, plane) -> np.ndarray:
        """The object's silhouette inside a depth-hole mask: the hole less the D435's dropout band
        around a depth discontinuity (``edge_band_px`` on the sides and the top; not at the foot, which
        meets its support without a depth step) and, on its left, the stereo
        shadow: background just left of a nearer object is hidden from the right imager over the
        disparity difference ``fx * baseline * (1 / z_object - 1 / z_background)`` pixels, with the
        object at its footprint's front edge (the mask's ray-plane hit nearest the camera) and the
        background the measured depth just left of each row. A template fitted to the whole hole comes
        out ~30 % wide (a 66 mm glass bottle: 84 mm at 320x240, 70 mm without the band; test)."""
        import cv2

        k = self.edge_band_px
        sil = m.copy()
        ys, xs = np.nonzero(m)
        if k:  # the sides and the top; the foot stands on the support, with no depth step to lose there
            sil = cv2.erode(m.astype(np.uint8), np.ones((1, 2 * k + 1), np.uint8)).astype(bool)
            for u in np.unique(xs):
                sil[ys[xs == u].min():ys[xs == u].min() + k, u] = False
        if self.stereo_baseline_m <= 0:
            return sil
        rays = _rays(intr, ys.astype(float), xs.astype(float))
        denom = rays @ plane[:3]
        ok = denom < -1e-6
        if not ok.any():
            return sil
        z_obj = float(np.min(-plane[3] / denom[ok]))  # camera z of the nearest plane hit (rays have z = 1)
        fxb = float(intr.fx) * self.stereo_baseline_m
        for v in np.unique(ys):
            u0 = int(xs[ys == v].min())
            left = d[v, max(0, u0 - 8):u0]
            left = left[left > 0]
            if not len(left):
                continue
            n = int(round(fxb * (1.0 / z_obj - 1.0 / float(np.median(left)))))
            if n > k:
                sil[v, u0:u0 + n] = False
        return sil

    # ---- silhouette fit
    def _render(self, x, ctx, v, u) -> np.ndarray:
        """z-depth (camera frame) of the template at parameters x along pixels (v, u); inf = miss."""
        import open3d as o3d

        scene, intr, Tcg = ctx["scene"], ctx["intr"], ctx["Tcg"]
        tx, ty, th, a, b = x
        S = np.array([math.exp(a), math.exp(a), math.exp(b)])
        c, s = math.cos(th), math.sin(th)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        dirs_c = _rays(intr, v, u)
        # camera frame -> plane frame G -> object frame (unscaled template)
        Rgc = Tcg[:3, :3].T
        o_g = -Rgc @ Tcg[:3, 3]
        d_g = dirs_c @ Rgc.T
        o_o = ((o_g - np.array([tx, ty, 0.0])) @ R) / S
        d_o = (d_g @ R) / S
        rays = np.concatenate([np.broadcast_to(o_o, d_o.shape), d_o], 1).astype(np.float32)
        t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
        return t  # with dirs (x, y, 1) the ray parameter is the z-depth; inf where missed

    def _fit(self, d, m, intr, plane, category) -> dict:
        from scipy.optimize import minimize

        from tamma_lerobot.perception.pose import plane_frame

        tpl, scene = self._scene(category)
        H, W = d.shape
        ys, xs = np.nonzero(m)
        pad = 12
        v0, v1 = max(0, ys.min() - pad), min(H, ys.max() + pad + 1)
        u0, u1 = max(0, xs.min() - pad), min(W, xs.max() + pad + 1)
        st = self.stride
        vv, uu = np.mgrid[v0:v1:st, u0:u1:st]
        vv, uu = vv.ravel(), uu.ravel()
        mk = m[vv, uu]
        dz = d[vv, uu].astype(np.float64)
        has_d = mk & (dz > 0)
        # plane frame G in the camera frame (Tcg: p_cam = Tcg @ p_G)
        rays_m = _rays(intr, ys.astype(float), xs.astype(float))
        n, off = plane[:3], plane[3]
        denom = rays_m @ n
        tp = np.where(denom < -1e-6, -off / np.where(denom < -1e-6, denom, -1.0), np.inf)
        if not np.isfinite(tp).any():
            return {"iou": 0.0, "params": None, "n_evals": 0, "x": None, "ctx": None}
        hits = rays_m[np.isfinite(tp)] * tp[np.isfinite(tp), None]
        Tcg = plane_frame(plane, hits.mean(0))
        ctx = {"tpl": tpl, "scene": scene, "intr": intr, "Tcg": Tcg}
        Rgc = Tcg[:3, :3].T
        hits_g = (hits - Tcg[:3, 3]) @ Rgc.T
        cam_g = -Rgc @ Tcg[:3, 3]
        # the mask's ray-plane hit nearest the camera is the footprint's front edge
        dist = np.linalg.norm(hits_g[:, :2] - cam_g[:2], axis=1)
        front = hits_g[np.argmin(dist), :2]
        away = front - cam_g[:2]
        away /= max(np.linalg.norm(away), 1e-9)
        sym = tpl.symmetry
        yaws = (
            [0.0]
            if sym.kind == "continuous"
            else [k * sym.period_rad / self.n_yaw_starts for k in range(self.n_yaw_starts)]
        )
        n_mask = int(mk.sum())
        evals = [0]

        def cost(x):
            evals[0] += 1
            z = self._render(x, ctx, vv, uu)
            hit = np.isfinite(z)
            inter = int((hit & mk).sum())
            union = int((hit | mk).sum())
            iou = inter / max(union, 1)
            c = 1.0 - iou
            if has_d.any():
                e = np.where(hit[has_d], np.minimum(np.abs(z[has_d] - dz[has_d]), 0.03), 0.03)
                c += 0.5 * float(e.mean()) / 0.03 * has_d.sum() / max(n_mask, 1)
            c += 0.05 * (x[3] ** 2 + x[4] ** 2)  # weak size prior
            return c

        cont = sym.kind == "continuous"
        free = [0, 1, 3, 4] if cont else [0, 1, 2, 3, 4]  # yaw does nothing under continuous symmetry
        steps = np.array([0.015, 0.015, 0.4, 0.12, 0.12])

        def nelder_mead(x0, scale):
            simplex = np.array(
                [x0[free]]
                + [x0[free] + np.eye(len(free))[k] * steps[free][k] * scale for k in range(len(free))]
            )

            def f(y):
                x = x0.copy()
                x[free] = y
                return cost(x)

            r = minimize(
                f,
                x0[free],
                method="Nelder-Mead",
                options={"initial_simplex": simplex, "maxfev": self.max_evals, "xatol": 5e-4, "fatol": 1e-4},
            )
            x = x0.copy()
            x[free] = r.x
            return float(r.fun), x

        best = None
        for yaw in yaws:
            centre = front + away * tpl.radius_xy
            c, s = math.cos(yaw), math.sin(yaw)
            bc = np.array(
                [
                    c * tpl.bbox_centre[0] - s * tpl.bbox_centre[1],
                    s * tpl.bbox_centre[0] + c * tpl.bbox_centre[1],
                ]
            )
            r = nelder_mead(np.array([centre[0] - bc[0], centre[1] - bc[1], yaw, 0.0, 0.0]), 1.0)
            if best is None or r[0] < best[0]:
                best = r
        best = min(
            best, nelder_mead(best[1], 0.4), key=lambda r: r[0]
        )  # restart: escapes a collapsed simplex
        x = best[1]
        z = self._render(x, ctx, vv, uu)
        hit = np.isfinite(z)
        iou = float((hit & mk).sum() / max((hit | mk).sum(), 1))
        return {
            "iou": iou,
            "params": {
                "x_m": float(x[0]),
                "y_m": float(x[1]),
                "yaw_rad": float(x[2]),
                "scale_xy": math.exp(x[3]),
                "scale_z": math.exp(x[4]),
            },
            "n_evals": evals[0],
            "x": x,
            "ctx": ctx,
        }


# ---- diffusion --------------------------------------------------------------------------------
class DiffusionDepthCompleter(DepthCompleter):
    """Marigold-style diffusion depth (``diffusers.MarigoldDepthPipeline``) from *local* weights only.

    ``weights_dir`` must hold a saved pipeline (``model_index.json`` and its components), e.g. made on a
    machine with internet by ``huggingface-cli download prs-eth/marigold-depth-v1-1 --local-dir DIR``
    (about 2 GB) and copied here; nothing is ever downloaded (``local_files_only=True``). The pipeline's
    affine-invariant prediction (depth, or disparity for ``prediction_type="disparity"``) is aligned to the
    measured depth by least squares on the valid pixels (inside ``mask`` dilated, when a mask is given),
    then fills the holes (only those inside the mask when a mask is given). On a CPU a 640x480 frame
    takes seconds to minutes depending on the model; the TaMMa paper runs 20 DDIM steps on a GPU.
    """

    name = "diffusion"

    def __init__(
        self,
        weights_dir,
        num_inference_steps: int | None = None,
        processing_resolution: int | None = None,
        ensemble_size: int = 1,
        device: str = "cpu",
        seed: int = 0,
    ):
        super().__init__()
        self.weights_dir = Path(weights_dir).expanduser()
        if not (self.weights_dir / "model_index.json").is_file():
            raise DepthCompletionError(
                f"no Marigold weights in {self.weights_dir} (model_index.json missing): on a machine with "
                "internet run `huggingface-cli download prs-eth/marigold-depth-v1-1 --local-dir "
                f"{self.weights_dir}` and copy the directory here; weights are never downloaded at run time"
            )
        self.num_inference_steps = num_inference_steps
        self.processing_resolution = processing_resolution
        self.ensemble_size = int(ensemble_size)
        self.device = device
        self.seed = int(seed)
        self._pipe = None

    def load(self):
        if self._pipe is None:
            import importlib.util

            if importlib.util.find_spec("transformers") is None:
                raise DepthCompletionError(
                    "the diffusion completer needs `transformers` (diffusers' MarigoldDepthPipeline uses its "
                    "CLIP text encoder), which is not installed: pip install transformers; weights stay in "
                    f"{self.weights_dir}"
                )
            from diffusers import MarigoldDepthPipeline

            try:
                pipe = MarigoldDepthPipeline.from_pretrained(str(self.weights_dir), local_files_only=True)
            except Exception as e:  # report the directory and the cause in one line
                first = next((ln.strip() for ln in str(e).splitlines() if ln.strip()), "")
                raise DepthCompletionError(
                    f"cannot load a MarigoldDepthPipeline from {self.weights_dir}: "
                    f"{type(e).__name__}: {first}"
                ) from e
            self._pipe = pipe.to(self.device)
            self._pipe.set_progress_bar_config(disable=True)
        return self._pipe

    def predict(self, rgb) -> np.ndarray:
        """The pipeline's raw (H, W) affine-invariant prediction for ``rgb`` (uint8 (H, W, 3))."""
        import torch

        pipe = self.load()
        img = np.asarray(rgb, np.float32) / 255.0
        gen = torch.Generator(device="cpu").manual_seed(self.seed)
        kw = {
            "num_inference_steps": self.num_inference_steps,
            "ensemble_size": self.ensemble_size,
            "processing_resolution": self.processing_resolution,
            "generator": gen,
            "output_type": "np",
        }
        kw = {k: v for k, v in kw.items() if v is not None}
        with torch.no_grad():
            pred = pipe(img, **kw).prediction
        return np.asarray(pred, np.float64).reshape(img.shape[0], img.shape[1])

    def complete(
        self, depth_m, rgb=None, mask=None, intrinsics=None, T_map_cam=None, category=None, mask_kind="object"
    ) -> np.ndarray:
        import cv2

        t0 = time.perf_counter()
        d = check_depth(depth_m, rgb=rgb, mask=mask, intrinsics=intrinsics, T_map_cam=T_map_cam)
        if rgb is None:
            raise DepthCompletionError(
                "the diffusion completer needs the rgb image (it predicts depth from colour)"
            )
        pred = self.predict(rgb)
        disparity = getattr(self.load().config, "prediction_type", "depth") == "disparity"
        valid = d > 0
        region = valid
        if mask is not None:
            near = cv2.dilate(np.asarray(mask, np.uint8), np.ones((61, 61), np.uint8)).astype(bool)
            if (near & valid).sum() >= 50:
                region = near & valid
        y = 1.0 / d[region] if disparity else d[region].astype(np.float64)
        A = np.stack([pred[region], np.ones(int(region.sum()))], 1)
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        aligned = coef[0] * pred + coef[1]
        if disparity:
            aligned = np.where(aligned > 1e-6, 1.0 / np.maximum(aligned, 1e-6), 0.0)
        aligned = np.clip(aligned, 0.0, None).astype(np.float32)
        holes = ~valid if mask is None else (~valid & np.asarray(mask, bool))
        out = d.copy()
        out[holes] = aligned[holes]
        if mask is not None:  # the other holes: classical
            rest = out <= 0
            if rest.any():
                out = np.where(rest, fill_holes_classical(out), out)
        self.last_report = {
            "backend": self.name,
            "scale": float(coef[0]),
            "shift": float(coef[1]),
            "disparity": disparity,
            "time_s": time.perf_counter() - t0,
        }
        return out


def make_completer(kind: str = "classical", **kw) -> DepthCompleter:
    """``classical`` | ``shape_prior`` | ``diffusion`` (``weights_dir=...``)."""
    kinds = {
        "classical": ClassicalCompleter,
        "shape_prior": ShapePriorCompleter,
        "diffusion": DiffusionDepthCompleter,
    }
    if kind not in kinds:
        raise DepthCompletionError(f"unknown depth completer {kind!r}: use one of {', '.join(kinds)}")
    return kinds[kind](**kw)


__all__ = [
    "ClassicalCompleter",
    "DepthCompleter",
    "DepthCompletionError",
    "DiffusionDepthCompleter",
    "ShapePriorCompleter",
    "check_depth",
    "fill_holes_classical",
    "fill_holes_ip_basic",
    "fill_holes_scanline",
    "flood_fill_mask",
    "make_completer",
]
