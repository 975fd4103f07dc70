"""Differentiable rasterisation of 3D Gaussians in plain PyTorch: ``rasterize`` (tiled, the fast
path) and ``rasterize_dense`` (pixels x Gaussians, the obviously correct reference).

Conventions (the same as the rest of ``tamma_lerobot.perception``):

- ``T_map_cam`` maps camera coordinates to the map (``p_map = T_map_cam @ p_cam``), OpenCV camera
  axes (x right, y down, z forward).
- Pixel ``(u, v)`` has its centre at integer coordinates ``(u, v)``: a camera point projects to
  ``u = fx x / z + cx`` (so ``PinholeIntrinsics.from_fovy``'s ``cx = (W - 1) / 2`` is the image
  centre, and ``depth_to_points`` unprojects exactly what is rendered here).
- ``quats`` are (w, x, y, z), not necessarily normalised; scales are given as logarithms; opacity as
  a logit (alpha = sigmoid). Colours are view-independent (degree-0 spherical harmonics only, i.e.
  plain RGB), composited as given (the caller keeps them in [0, 1]).

Pipeline (``rasterize``), each stage a function of its own:

1. ``project_gaussians``: map-to-camera transform, EWA splatting of the 3D covariance
   ``Sigma = R S S^T R^T`` through the perspective Jacobian (camera-space x/z, y/z clamped to 1.3x the
   field of view as in 3DGS), plus a 0.3 px^2 low-pass dilation; 3-sigma screen-space extents
   ``r_x = 3 sqrt(Sigma2d_xx)``, ``r_y = 3 sqrt(Sigma2d_yy)`` (the exact bounding box of the 3-sigma
   ellipse); culling of Gaussians nearer than ``near`` or outside the image.
2. ``bin_tiles``: one (Gaussian, tile) pair per tile a Gaussian's box touches, sorted by tile then by
   depth (camera z of the centre), the first ``k_cap`` of each tile kept (the K cap: an
   approximation where a tile holds more; ``stats`` reports how often it bites).
3. ``_composite_tiles``: front-to-back alpha compositing per tile with a cumulative product; tiles
   are processed in chunks of similar list length (padded to the chunk's longest), Gaussians in
   blocks of 64, by ``_TileComposite``, an autograd Function with 3DGS's hand-written backward pass
   (autograd through the same ops was about 2x slower and kept every intermediate).

The contribution rule is the same in both paths: Gaussian i adds to pixel p iff p lies inside its
3-sigma box, and ``alpha_i(p) = min(0.99, sigmoid(o_i) exp(-0.5 d^T conic d))`` is at least 1/255.
With a K cap no tile exceeds, ``rasterize == rasterize_dense`` up to float rounding (tested to 1e-5,
values and gradients; the dense path is plain autograd). Gradients reach every Gaussian parameter;
the pixel-space means (``info["means2d"]``) keep their gradient for densification when the caller
calls ``retain_grad()`` on them (``DefaultStrategy.step_pre_backward`` does).

Outputs: ``rgb`` (H, W, 3), ``alpha`` (H, W) = sum of weights, ``depth`` (H, W) = the expected z-depth
*normalised by alpha* (``depth_acc / alpha``, 0 where alpha < 1e-4: comparable to a depth sensor's
z-depth), ``depth_acc`` (H, W) = the raw alpha-weighted depth, ``extra`` (H, W, C) the composited
``extra_channels`` (not normalised, no background), ``info`` (per-Gaussian tensors) and ``stats``;
with ``median_depth=True`` also ``depth_median`` (H, W): the depth of the Gaussian at which the
transmittance falls below 0.5 (0 where it never does; no gradient). The expected depth leaks: a
surface of 99.6 % coverage over a floor 0.7 m below reads 3 mm too deep; the median does not.

Early termination (``t_min``, 3DGS's 1e-4): a pixel's compositing stops before the contribution that
would take its transmittance below ``t_min``; both paths apply the rule, the tiled one also uses it to
stop work once every pixel of a chunk of tiles has terminated (on a CPU this saves real time).

``backend="gsplat"`` hands the same inputs to gsplat's CUDA rasteriser (needs gsplat and CUDA; it
has no K cap and its own tile extents, so it agrees approximately, not bit for bit). It could not be
tested on the CPU-only machine this was written on.
"""

from __future__ import annotations

import math

import torch
from torch.utils.checkpoint import checkpoint

ALPHA_MAX = 0.99
ALPHA_MIN = 1.0 / 255.0
EPS2D = 0.3  # px^2 low-pass dilation of the projected covariance
SIGMA_EXTENT = 3.0
DEFAULT_K_CAP = 1024
_CHUNK_ELEMS = 1 << 19  # tiles x pixels x K elements per compositing block (fits a CPU cache)
_KB = 64  # Gaussians per compositing block
_GROUP = 0.7  # a chunk takes tiles whose lists are at least this fraction of its longest
T_MIN = 1e-4  # 3DGS's early termination: a pixel stops once its transmittance would fall below this


class RasterizerError(ValueError):
    """Bad input to the rasteriser; the message names the cause and the fix."""


# ---- geometry -----------------------------------------------------------------------------------


def quat_to_rotmat(quats: torch.Tensor) -> torch.Tensor:
    """(N, 4) quaternions (w, x, y, z), any norm, to (N, 3, 3) rotation matrices."""
    q = quats / quats.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(*q.shape[:-1], 3, 3)


def rotmat_to_quat(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices to (..., 4) unit quaternions (w, x, y, z), w >= 0."""
    m = R
    t = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cands = torch.stack([
        torch.stack([1 + t, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
        torch.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                     m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
        torch.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0],
                     1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], m[..., 1, 2] + m[..., 2, 1]], -1),
        torch.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1],
                     1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1),
    ], -2)  # (..., 4, 4): row i is 4 q_i q (numerically best where q_i is largest)
    diag = torch.stack([1 + t, 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                        1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1)
    best = diag.argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def quat_multiply(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Hamilton product q1 q2 of (..., 4) quaternions (w, x, y, z): the rotation q2, then q1."""
    w1, x1, y1, z1 = q1.unbind(-1)
    w2, x2, y2, z2 = q2.unbind(-1)
    return torch.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], -1)


def covariance_3d(quats: torch.Tensor, log_scales: torch.Tensor) -> torch.Tensor:
    """(N, 3, 3) world covariances R diag(s^2) R^T."""
    M = quat_to_rotmat(quats) * torch.exp(log_scales)[..., None, :]
    return M @ M.transpose(-1, -2)


def _world_to_cam(T_map_cam, device, dtype) -> tuple[torch.Tensor, torch.Tensor]:
    T = torch.as_tensor(T_map_cam, dtype=torch.float64)
    if T.shape != (4, 4) or not torch.isfinite(T).all():
        raise RasterizerError(f"T_map_cam must be a finite 4x4 camera pose (p_map = T @ p_cam), got shape "
                              f"{tuple(T.shape)}")
    R_cw = T[:3, :3].T
    t_cw = -R_cw @ T[:3, 3]
    return R_cw.to(device=device, dtype=dtype), t_cw.to(device=device, dtype=dtype)


def project_gaussians(means, quats, log_scales, T_map_cam, intrinsics, near: float = 0.05) -> dict:
    """Project N Gaussians into the camera: ``means2d`` (N, 2) px, ``depths`` (N,) camera z,
    ``conics`` (N, 3) (a, b, c of the inverse 2D covariance), ``cov2d`` (N, 2, 2), ``radii`` (N, 2)
    3-sigma half-extents in px (no grad) and ``valid`` (N,) (in front of ``near`` with a proper
    covariance; not yet culled against the image)."""
    R, t = _world_to_cam(T_map_cam, means.device, means.dtype)
    p = means @ R.T + t
    x, y, z = p.unbind(-1)
    valid = z > near
    zs = torch.where(valid, z, torch.ones_like(z))  # keeps NaNs out of the gradients of culled ones
    fx, fy, cx, cy = (float(intrinsics.fx), float(intrinsics.fy), float(intrinsics.cx), float(intrinsics.cy))
    W, H = int(intrinsics.width), int(intrinsics.height)
    # 3DGS / gsplat: clamp the Jacobian's evaluation point to 1.3x the field of view
    lim_xn, lim_xp = (cx + 0.5) / fx + 0.3 * W / (2 * fx), (W - 0.5 - cx) / fx + 0.3 * W / (2 * fx)
    lim_yn, lim_yp = (cy + 0.5) / fy + 0.3 * H / (2 * fy), (H - 0.5 - cy) / fy + 0.3 * H / (2 * fy)
    tx = zs * torch.clamp(x / zs, -lim_xn, lim_xp)
    ty = zs * torch.clamp(y / zs, -lim_yn, lim_yp)
    zero = torch.zeros_like(zs)
    J = torch.stack([fx / zs, zero, -fx * tx / zs**2, zero, fy / zs, -fy * ty / zs**2], -1).reshape(-1, 2, 3)
    cov_cam = R @ covariance_3d(quats, log_scales) @ R.T
    cov2d = J @ cov_cam @ J.transpose(-1, -2)
    cov2d = cov2d + EPS2D * torch.eye(2, dtype=cov2d.dtype, device=cov2d.device)
    a, b, c = cov2d[:, 0, 0], cov2d[:, 0, 1], cov2d[:, 1, 1]
    det = a * c - b * b
    valid = valid & (det > 0)
    det_s = torch.where(valid, det, torch.ones_like(det))
    conics = torch.stack([c / det_s, -b / det_s, a / det_s], -1)
    means2d = torch.stack([fx * x / zs + cx, fy * y / zs + cy], -1)
    with torch.no_grad():
        radii = SIGMA_EXTENT * torch.sqrt(torch.stack([a, c], -1).clamp_min(0))
        radii = torch.where(valid[:, None], radii, torch.zeros_like(radii))
    return {"means2d": means2d, "depths": z, "conics": conics, "cov2d": cov2d, "radii": radii, "valid": valid}


def _in_image(means2d, radii, valid, W, H) -> torch.Tensor:
    m = means2d.detach()
    return (valid & (m[:, 0] + radii[:, 0] >= 0) & (m[:, 0] - radii[:, 0] <= W - 1)
            & (m[:, 1] + radii[:, 1] >= 0) & (m[:, 1] - radii[:, 1] <= H - 1))


def _alpha(px, py, mu, conic, opac, rad):
    """alpha (..., P, K) of K Gaussians at P pixel centres, the contribution rule applied."""
    dx = px[..., :, None] - mu[..., None, :, 0]
    dy = py[..., :, None] - mu[..., None, :, 1]
    a, b, c = conic[..., None, :, 0], conic[..., None, :, 1], conic[..., None, :, 2]
    power = -0.5 * (a * dx * dx + c * dy * dy) - b * dx * dy
    alpha = torch.clamp(opac[..., None, :] * torch.exp(power), max=ALPHA_MAX)
    keep = ((dx.abs() <= rad[..., None, :, 0]) & (dy.abs() <= rad[..., None, :, 1]) & (alpha >= ALPHA_MIN))
    return torch.where(keep, alpha, torch.zeros_like(alpha))


def _composite(alpha, feats, t_min: float = 0.0, zcol: int | None = None):
    """Front-to-back: weights w_k = alpha_k prod_{j<k} (1 - alpha_j); returns (sum_k w_k f_k, sum_k w_k,
    median depth or None). Early termination (3DGS): contribution k is dropped, and so is every later
    one, once prod_{j<=k} (1 - alpha_j) < ``t_min``. Median depth: ``feats[:, zcol]`` of the
    contribution that takes the transmittance from >= 0.5 to < 0.5 (0 if it never gets there)."""
    if t_min > 0:
        with torch.no_grad():
            keep = torch.cumprod(1.0 - alpha, dim=-1) >= t_min
        alpha = alpha * keep
    trans = torch.cumprod(1.0 - alpha, dim=-1)
    after = trans
    trans = torch.cat([torch.ones_like(trans[..., :1]), trans[..., :-1]], dim=-1)
    w = alpha * trans
    med = None
    if zcol is not None:
        with torch.no_grad():
            med = (((trans >= 0.5) & (after < 0.5)).to(feats.dtype) @ feats[..., zcol:zcol + 1])[..., 0]
    return w @ feats, w.sum(-1), med


# ---- tiles --------------------------------------------------------------------------------------


def bin_tiles(means2d, radii, depths, visible, W: int, H: int, tile: int = 16, k_cap: int = DEFAULT_K_CAP) -> dict:
    """(Gaussian, tile) pairs sorted by tile, then by depth, capped at ``k_cap`` per tile.

    Returns ``lists`` (T_nonempty, K) Gaussian ids per non-empty tile (-1 padded, depth order),
    ``lengths`` (T_nonempty,), ``tile_ids`` (T_nonempty,) and ``stats``."""
    dev = means2d.device
    ntx, nty = -(-W // tile), -(-H // tile)
    n = means2d.shape[0]
    m = means2d.detach()
    lo = torch.floor((m - radii) / tile).long()
    hi = torch.floor((m + radii) / tile).long()
    tx0, tx1 = lo[:, 0].clamp(0, ntx - 1), hi[:, 0].clamp(0, ntx - 1)
    ty0, ty1 = lo[:, 1].clamp(0, nty - 1), hi[:, 1].clamp(0, nty - 1)
    nx, ny = tx1 - tx0 + 1, ty1 - ty0 + 1
    cnt = torch.where(visible, nx * ny, torch.zeros_like(nx))
    gid = torch.repeat_interleave(torch.arange(n, device=dev), cnt)
    start = torch.cumsum(cnt, 0) - cnt
    off = torch.arange(gid.shape[0], device=dev) - start[gid]
    tid = (ty0[gid] + off // nx[gid]) * ntx + tx0[gid] + off % nx[gid]
    # depth rank of every Gaussian (stable: ties keep index order, as in rasterize_dense)
    order = torch.sort(depths.detach(), stable=True).indices
    rank = torch.empty_like(order)
    rank[order] = torch.arange(n, device=dev)
    key = tid * n + rank[gid]
    key, perm = torch.sort(key)
    gid, tid = gid[perm], tid[perm]
    per_tile = torch.bincount(tid, minlength=ntx * nty)
    tile_start = torch.cumsum(per_tile, 0) - per_tile
    pos = torch.arange(gid.shape[0], device=dev) - tile_start[tid]
    keep = pos < k_cap
    nonempty = torch.nonzero(per_tile > 0).squeeze(1)
    lengths = per_tile[nonempty].clamp(max=k_cap)
    row_of_tile = torch.full((ntx * nty,), -1, dtype=torch.long, device=dev)
    row_of_tile[nonempty] = torch.arange(nonempty.shape[0], device=dev)
    kmax = int(lengths.max()) if lengths.numel() else 0
    lists = torch.full((nonempty.shape[0], kmax), -1, dtype=torch.long, device=dev)
    lists[row_of_tile[tid[keep]], pos[keep]] = gid[keep]
    over = per_tile - k_cap
    stats = {
        "n_visible": int(visible.sum()),
        "n_pairs": int(gid.shape[0]),
        "n_tiles": int(ntx * nty),
        "n_tiles_nonempty": int(nonempty.shape[0]),
        "max_per_tile": int(per_tile.max()) if per_tile.numel() else 0,
        "k_cap": int(k_cap),
        "n_tiles_capped": int((over > 0).sum()),
        "n_pairs_dropped": int(over.clamp_min(0).sum()),
    }
    return {"lists": lists, "lengths": lengths, "tile_ids": nonempty, "ntx": ntx, "nty": nty, "stats": stats}


def _alpha_sep(px, py, mu, conic, opac, rad):
    """``_alpha`` for a tile's pixel grid, separably: px (B, X), py (B, Y), K Gaussians per tile ->
    dx (B, 1, X, K), dy (B, Y, 1, K), raw = opac exp(power) inside the box (B, Y, X, K), alpha."""
    dx = px[:, None, :, None] - mu[:, None, None, :, 0]
    dy = py[:, :, None, None] - mu[:, None, None, :, 1]
    a, b, c = (conic[:, None, None, :, i] for i in range(3))
    power = torch.addcmul((-0.5 * a * dx * dx) + (-0.5 * c * dy * dy), -b * dx, dy)  # 3 full-size passes
    ox = opac[:, None, None, :] * (dx.abs() <= rad[:, None, None, :, 0])
    my = (dy.abs() <= rad[:, None, None, :, 1]).to(power.dtype)
    raw = torch.exp(power) * ox * my  # 0 outside the 3-sigma box
    alpha = raw.clamp(max=ALPHA_MAX)
    alpha = torch.where(alpha >= ALPHA_MIN, alpha, 0.0)
    return dx, dy, raw, alpha


def _block(alpha, tu, tm, t_min):
    """One block of K' contributions given the transmittance before it, unmasked ``tu`` (decides
    termination) and of the kept contributions ``tm`` (B, Y, X): kept alpha, exclusive transmittance,
    weights and both transmittances after the block."""
    cu = tu[..., None] * torch.cumprod(1.0 - alpha, dim=-1)
    a = alpha * (cu >= t_min) if t_min > 0 else alpha
    one_m = 1.0 - a
    cm = torch.cumprod(one_m, dim=-1)
    trans = tm[..., None] * cm / one_m
    return a, one_m, trans, a * trans, cu[..., -1], tm * cm[..., -1]


class _TileComposite(torch.autograd.Function):
    """Alpha compositing of B tiles of Y x X pixels against K depth-sorted Gaussians each, in blocks
    of ``kb`` Gaussians front to back, stopping once every pixel of the chunk has terminated, with a
    hand-written backward pass (3DGS's, blocks back to front: alpha recomputed,
    dL/dalpha_k = T_k dL/dw_k - sum_{j>k} w_j dL/dw_j / (1 - alpha_k)), so nothing of size
    B x Y x X x K is kept between the passes. Checked against autograd through ``rasterize_dense``.

    px (B, X), py (B, Y): pixel coordinates; mu (B, K, 2), conic (B, K, 3), opac (B, K) (0 for
    padding), rad (B, K, 2), feats (B, K, F). Returns (B, Y, X, F + 1): features, then alpha."""

    @staticmethod
    def forward(ctx, px, py, mu, conic, opac, rad, feats, kb, t_min, zcol):
        B, K = opac.shape
        Y, X = py.shape[1], px.shape[1]
        feats1 = torch.cat([feats, torch.ones_like(feats[..., :1])], -1)
        out = torch.zeros((B, Y * X, feats1.shape[-1]), dtype=feats.dtype, device=feats.device)
        med = torch.zeros((B, Y * X, 1), dtype=feats.dtype, device=feats.device) if zcol is not None else None
        tu = torch.ones((B, Y, X), dtype=feats.dtype, device=feats.device)
        tm = tu
        starts = []
        for k0 in range(0, K, kb):
            sl = slice(k0, k0 + kb)
            alpha = _alpha_sep(px, py, mu[:, sl], conic[:, sl], opac[:, sl], rad[:, sl])[3]
            starts.append((tu, tm))
            _, one_m, trans, w, tu, tm = _block(alpha, tu, tm, t_min)
            out = out + w.reshape(B, Y * X, -1) @ feats1[:, sl]
            if med is not None:
                cross = ((trans >= 0.5) & (trans * one_m < 0.5)).to(feats.dtype).reshape(B, Y * X, -1)
                med = med + cross @ feats[:, sl, zcol:zcol + 1]
            if t_min > 0 and bool((tu < t_min).all()):
                break
        ctx.kb, ctx.t_min, ctx.starts = kb, t_min, starts
        ctx.save_for_backward(px, py, mu, conic, opac, rad, feats1)
        if med is not None:
            out = torch.cat([out, med], -1)  # no gradient flows through the median depth
        return out.reshape(B, Y, X, -1)

    @staticmethod
    def backward(ctx, grad):
        px, py, mu, conic, opac, rad, feats1 = ctx.saved_tensors
        kb, t_min, starts = ctx.kb, ctx.t_min, ctx.starts
        B = opac.shape[0]
        Y, X = py.shape[1], px.shape[1]
        gr = grad.reshape(B, Y * X, -1)[..., :feats1.shape[-1]]
        d_mu, d_conic = torch.zeros_like(mu), torch.zeros_like(conic)
        d_opac, d_feats = torch.zeros_like(opac), torch.zeros_like(feats1)
        after = torch.zeros((B, Y, X), dtype=gr.dtype, device=gr.device)  # sum_{j beyond} w_j dL/dw_j
        for bi in range(len(starts) - 1, -1, -1):
            sl = slice(bi * kb, bi * kb + kb)
            cn = conic[:, sl]
            dx, dy, raw, alpha = _alpha_sep(px, py, mu[:, sl], cn, opac[:, sl], rad[:, sl])
            a, one_m, trans, w, _, _ = _block(alpha, *starts[bi], t_min)
            k = a.shape[-1]
            d_feats[:, sl] = w.reshape(B, Y * X, k).transpose(1, 2) @ gr
            gw = (gr @ feats1[:, sl].transpose(1, 2)).reshape(B, Y, X, k)  # dL/dw
            wg = w * gw
            tot = wg.sum(-1)
            later = (after + tot)[..., None] - torch.cumsum(wg, -1)
            after = after + tot
            d_alpha = gw * trans - later / one_m
            # alpha = raw where kept, ALPHA_MIN <= raw <= ALPHA_MAX (clamped above, zeroed below)
            d_pow = torch.where((a > 0) & (raw <= ALPHA_MAX), d_alpha * raw, 0.0)  # dL/dpower
            dxk, dyk = dx[:, 0], dy[:, :, 0]  # (B, X, K'), (B, Y, K')
            s_x, s_y = d_pow.sum(1), d_pow.sum(2)  # (B, X, K'), (B, Y, K')
            s_xy = ((d_pow * dy).sum(1) * dxk).sum(1)
            s_dx, s_dx2 = (s_x * dxk).sum(1), (s_x * dxk * dxk).sum(1)
            s_dy, s_dy2 = (s_y * dyk).sum(1), (s_y * dyk * dyk).sum(1)
            ca, cb, cc = cn.unbind(-1)
            d_mu[:, sl] = torch.stack([ca * s_dx + cb * s_dy, cc * s_dy + cb * s_dx], -1)
            d_conic[:, sl] = torch.stack([-0.5 * s_dx2, -s_xy, -0.5 * s_dy2], -1)
            o = opac[:, sl]
            d_opac[:, sl] = torch.where(o > 0, s_x.sum(1) / o.clamp_min(1e-30), 0.0)  # raw = opac x (...)
        return None, None, d_mu, d_conic, d_opac, None, d_feats[..., :-1], None, None, None


def _chunk_fn(px, py, mu, conic, opac, rad, feats, t_min=0.0, zcol=None):
    """Reference compositing by autograd (used by ``rasterize_dense``): P pixels x K Gaussians."""
    alpha = _alpha(px, py, mu, conic, opac, rad)
    out, acc, med = _composite(alpha, feats, t_min, zcol)
    return torch.cat([out, acc[..., None]] + ([med[..., None]] if med is not None else []), -1)


def _composite_tiles(bins, means2d, conics, opac, radii, feats, tile: int, t_min: float, zcol=None,
                     kb: int | None = None):
    """Composite every non-empty tile; returns ((T_nonempty, tile, tile, F+1): features then alpha,
    the tile ids of its rows). Tiles are sorted by list length and grouped into chunks whose lists are
    within 30 % of the longest (little padding), at most ``_CHUNK_ELEMS`` elements per block."""
    kb = kb or _KB
    lists, lengths, tile_ids, ntx = bins["lists"], bins["lengths"], bins["tile_ids"], bins["ntx"]
    dev, dt = means2d.device, means2d.dtype
    nF = feats.shape[1]
    P = tile * tile
    loc = torch.arange(tile, device=dev, dtype=dt)
    order = torch.argsort(lengths, descending=True)
    lens = lengths[order].tolist()
    outs, rows = [], []
    i = 0
    while i < len(lens):
        kc = max(1, lens[i])
        bmax = max(1, _CHUNK_ELEMS // (P * min(kb, kc)))
        j = i + 1
        while j < len(lens) and j - i < bmax and lens[j] >= _GROUP * kc:
            j += 1
        sel = order[i:j]
        i = j
        g = lists[sel, :kc]
        ok = g >= 0
        gc = g.clamp_min(0)
        t = tile_ids[sel]
        px = ((t % ntx) * tile).to(dt)[:, None] + loc
        py = ((t // ntx) * tile).to(dt)[:, None] + loc
        o = torch.where(ok, opac[gc], torch.zeros((), dtype=dt, device=dev))
        outs.append(_TileComposite.apply(px, py, means2d[gc], conics[gc], o, radii[gc], feats[gc], kb, t_min, zcol))
        rows.append(sel)
    if not outs:
        return torch.zeros((0, tile, tile, nF + 1 + (zcol is not None)), dtype=dt, device=dev), tile_ids
    rows = torch.cat(rows)
    return torch.cat(outs), tile_ids[rows]


# ---- public entry points ------------------------------------------------------------------------


def _check(means, quats, log_scales, opacity_logits, colors, extra_channels, intrinsics):
    n = means.shape[0] if means.ndim == 2 else -1
    shapes = {"means": (means, 3), "quats": (quats, 4), "log_scales": (log_scales, 3), "colors": (colors, None)}
    for name, (t, d) in shapes.items():
        if t.ndim != 2 or t.shape[0] != n or (d is not None and t.shape[1] != d):
            raise RasterizerError(f"{name} has shape {tuple(t.shape)}: expected (N, {d or 'C'}) with N = "
                                  f"{n} from means (N, 3)")
    if opacity_logits.shape != (n,):
        raise RasterizerError(f"opacity_logits has shape {tuple(opacity_logits.shape)}: expected ({n},)")
    if extra_channels is not None and (extra_channels.ndim != 2 or extra_channels.shape[0] != n):
        raise RasterizerError(f"extra_channels has shape {tuple(extra_channels.shape)}: expected ({n}, C)")
    if not hasattr(intrinsics, "fx"):
        raise RasterizerError("intrinsics must be PinholeIntrinsics (fx, fy, cx, cy, width, height)")


def _features(colors, depths, extra_channels):
    parts = [colors, depths[:, None]]
    if extra_channels is not None:
        parts.append(extra_channels.to(colors.dtype))
    return torch.cat(parts, -1)


def _finish(img, n_col, background, has_extra, median):
    """Split the composited channels (features, alpha, [median depth]) into the output dict."""
    out = {}
    if median:
        out["depth_median"], img = img[..., -1], img[..., :-1]
    alpha, img = img[..., -1], img[..., :-1]
    rgb = img[..., :n_col]
    if background is not None:
        bg = torch.as_tensor(background, dtype=rgb.dtype, device=rgb.device)
        rgb = rgb + (1.0 - alpha)[..., None] * bg
    depth_acc = img[..., n_col]
    depth = torch.where(alpha > 1e-4, depth_acc / alpha.clamp_min(1e-4), torch.zeros_like(depth_acc))
    out.update({"rgb": rgb, "depth": depth, "depth_acc": depth_acc, "alpha": alpha})
    if has_extra:
        out["extra"] = img[..., n_col + 1:]
    return out


def rasterize(means, quats, log_scales, opacity_logits, colors, T_map_cam, intrinsics, *, tile: int = 16,
              k_cap: int = DEFAULT_K_CAP, near: float = 0.05, extra_channels=None, background=None,
              t_min: float = T_MIN, median_depth: bool = False, backend: str = "torch") -> dict:
    """Render N Gaussians from one camera: ``rgb`` (H, W, 3), ``depth`` (alpha-normalised expected
    z), ``depth_acc`` (raw alpha-weighted z), ``alpha``, ``extra`` (if ``extra_channels`` (N, C) is
    given), ``depth_median`` (if ``median_depth``), ``info`` (``means2d`` (N, 2), ``radii`` (N, 2),
    ``depths`` (N,), ``visible`` (N,)) and
    ``stats`` (counts; ``n_tiles_capped`` tiles had more than ``k_cap`` Gaussians, whose farthest
    ``n_pairs_dropped`` (Gaussian, tile) pairs were not composited).

    Runs on the device of ``means``. ``backend``: ``"torch"`` (this module), ``"gsplat"`` (gsplat's
    CUDA kernel; untested here) or ``"auto"`` (gsplat when importable and on CUDA, else torch)."""
    _check(means, quats, log_scales, opacity_logits, colors, extra_channels, intrinsics)
    if backend == "auto":
        backend = "gsplat" if means.is_cuda and _gsplat_available() else "torch"
    if backend == "gsplat":
        if median_depth:
            raise RasterizerError("median_depth is only computed by backend='torch'")
        return _rasterize_gsplat(means, quats, log_scales, opacity_logits, colors, T_map_cam, intrinsics, tile=tile,
                                 near=near, extra_channels=extra_channels, background=background)
    if backend != "torch":
        raise RasterizerError(f"unknown backend {backend!r}: use 'torch', 'gsplat' or 'auto'")
    if k_cap < 1 or tile < 1:
        raise RasterizerError(f"k_cap={k_cap} and tile={tile} must be >= 1")
    W, H = int(intrinsics.width), int(intrinsics.height)
    proj = project_gaussians(means, quats, log_scales, T_map_cam, intrinsics, near)
    visible = _in_image(proj["means2d"], proj["radii"], proj["valid"], W, H)
    bins = bin_tiles(proj["means2d"], proj["radii"], proj["depths"], visible, W, H, tile, k_cap)
    feats = _features(colors, proj["depths"], extra_channels)
    opac = torch.sigmoid(opacity_logits)
    zcol = colors.shape[1] if median_depth else None
    vals, rows = _composite_tiles(bins, proj["means2d"], proj["conics"], opac, proj["radii"], feats, tile, t_min, zcol)
    ntx, nty = bins["ntx"], bins["nty"]
    nC = feats.shape[1] + 1 + int(median_depth)
    full = torch.zeros((ntx * nty, tile, tile, nC), dtype=means.dtype, device=means.device)
    full = full.index_copy(0, rows, vals)
    img = full.reshape(nty, ntx, tile, tile, nC).permute(0, 2, 1, 3, 4).reshape(nty * tile, ntx * tile, nC)[:H, :W]
    out = _finish(img, colors.shape[1], background, extra_channels is not None, median_depth)
    out["info"] = {"means2d": proj["means2d"], "radii": proj["radii"], "depths": proj["depths"], "visible": visible,
                   "width": W, "height": H}
    out["stats"] = bins["stats"]
    return out


def rasterize_dense(means, quats, log_scales, opacity_logits, colors, T_map_cam, intrinsics, *, near: float = 0.05,
                    extra_channels=None, background=None, t_min: float = T_MIN, median_depth: bool = False,
                    pixel_chunk: int = 2048) -> dict:
    """The reference: every pixel against every Gaussian in front of the camera, sorted by depth, same
    contribution rule and outputs as ``rasterize`` but no tiles and no cap. Memory grows with pixels x
    Gaussians; pixels are processed in chunks (recomputed in the backward pass, so it stays bounded)."""
    _check(means, quats, log_scales, opacity_logits, colors, extra_channels, intrinsics)
    W, H = int(intrinsics.width), int(intrinsics.height)
    proj = project_gaussians(means, quats, log_scales, T_map_cam, intrinsics, near)
    valid = _in_image(proj["means2d"], proj["radii"], proj["valid"], W, H)  # the rest cannot touch a pixel
    z = proj["depths"]
    order = torch.sort(z.detach(), stable=True).indices
    order = order[valid[order]]
    feats = _features(colors, z, extra_channels)[order]
    mu, conic, rad = proj["means2d"][order], proj["conics"][order], proj["radii"][order]
    opac = torch.sigmoid(opacity_logits)[order]
    v, u = torch.meshgrid(torch.arange(H, device=means.device), torch.arange(W, device=means.device), indexing="ij")
    px, py = u.reshape(-1).to(means.dtype), v.reshape(-1).to(means.dtype)
    grad = torch.is_grad_enabled() and any(t.requires_grad for t in (mu, conic, opac, feats))
    chunks = []
    for s in range(0, H * W, pixel_chunk):
        args = (px[s:s + pixel_chunk], py[s:s + pixel_chunk], mu, conic, opac, rad, feats, t_min,
                colors.shape[1] if median_depth else None)
        chunks.append(checkpoint(_chunk_fn, *args, use_reentrant=False) if grad else _chunk_fn(*args))
    img = torch.cat(chunks).reshape(H, W, -1)
    out = _finish(img, colors.shape[1], background, extra_channels is not None, median_depth)
    out["info"] = {"means2d": proj["means2d"], "radii": proj["radii"], "depths": z, "visible": valid,
                   "width": W, "height": H}
    out["stats"] = {"n_visible": int(valid.sum())}
    return out


# ---- gsplat (CUDA) ------------------------------------------------------------------------------


def _gsplat_available() -> bool:
    try:
        import gsplat  # noqa: F401
    except ImportError:
        return False
    return torch.cuda.is_available()


def _rasterize_gsplat(means, quats, log_scales, opacity_logits, colors, T_map_cam, intrinsics, *, tile, near,
                      extra_channels, background) -> dict:
    """gsplat's CUDA rasteriser behind the same interface. NOT tested here (no CUDA, no gsplat on
    the development machine). gsplat puts pixel centres at +0.5, hence ``cx + 0.5``; its extents are
    its own and it has no K cap, so expect agreement with the torch path to ~1e-3, not 1e-5."""
    if not means.is_cuda or not _gsplat_available():
        raise RasterizerError("backend='gsplat' needs CUDA tensors and `pip install gsplat`; use backend='torch' "
                              "(pure PyTorch, CPU or CUDA) otherwise")
    from gsplat import rasterization

    dev, dt = means.device, means.dtype
    T = torch.as_tensor(T_map_cam, dtype=torch.float64)
    viewmat = torch.linalg.inv(T).to(device=dev, dtype=dt)
    K = torch.tensor([[intrinsics.fx, 0, intrinsics.cx + 0.5], [0, intrinsics.fy, intrinsics.cy + 0.5], [0, 0, 1]],
                     dtype=dt, device=dev)
    feats = colors if extra_channels is None else torch.cat([colors, extra_channels.to(dt)], -1)
    W, H = int(intrinsics.width), int(intrinsics.height)
    renders, alphas, meta = rasterization(means, quats, torch.exp(log_scales), torch.sigmoid(opacity_logits), feats,
                                          viewmat[None], K[None], W, H, near_plane=near, eps2d=EPS2D,
                                          tile_size=tile, render_mode="RGB+ED", packed=False)
    img, alpha = renders[0], alphas[0, ..., 0]
    n_col = colors.shape[1]
    depth = img[..., -1]
    out = {"rgb": img[..., :n_col], "depth": torch.where(alpha > 1e-4, depth, torch.zeros_like(depth)),
           "depth_acc": depth * alpha, "alpha": alpha}
    if background is not None:
        out["rgb"] = out["rgb"] + (1.0 - alpha)[..., None] * torch.as_tensor(background, dtype=dt, device=dev)
    if extra_channels is not None:
        out["extra"] = img[..., n_col:-1]
    m2d = meta["means2d"][0]
    radii = meta["radii"][0].to(dt)
    radii = radii[:, None].expand(-1, 2) if radii.ndim == 1 else radii
    out["info"] = {"means2d": m2d, "radii": radii, "depths": meta["depths"][0], "visible": (radii > 0).all(-1),
                   "width": W, "height": H}
    out["stats"] = {"n_visible": int((radii > 0).all(-1).sum()), "k_cap": math.inf, "n_tiles_capped": 0,
                    "n_pairs_dropped": 0}
    return out
