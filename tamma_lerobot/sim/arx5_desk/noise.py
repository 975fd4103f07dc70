"""A RealSense-D435-like depth noise model (pure numpy, seeded).

Applied to a clean metric z-depth image (float metres, 0 = no depth). Zero means "no depth",
as in the D435's z16 stream. Steps, in order:

1. Edge holes: a pixel whose depth differs from a 4-neighbour's by more than
   ``max(edge_abs_m, edge_rel * z)`` is set to 0, and the holes are dilated by
   ``edge_dilate_px`` (stereo matching fails on depth discontinuities).
2. Stereo shadow: the D435 computes depth in its left imager; background just left of a
   nearer object is hidden from the right imager and gets no depth. A pixel u is shadowed
   when a pixel u + k (k = 1 .. ``shadow_max_px``) has a disparity at least k larger
   (disparity in this image's pixels: d = fx * baseline / z).
3. Axial noise: Gaussian with sigma(z) = z^2 * sigma_disparity / (stereo_fx * baseline); with
   the D435's 50 mm baseline, fx ~ 447 px (848x480 depth stream, 87 deg HFOV) and 0.08 px
   subpixel RMS that is 0.36 % of z at 1 m (Intel quotes < 2 % at 2 m), 1.3 mm at 0.6 m.
4. Quantisation to ``quantum_m`` (z16 at the default depth scale of 1 mm).
5. Dropouts on transparent / reflective surfaces (``transparent_mask``): blobs of
   ``blob_px`` pixels lost with probability ``transparent_dropout``.
6. Random speckle dropouts: blobs lost with probability ``speckle_prob``.
7. Out of range: depth below ``min_z_m`` (D435 minimum distance ~0.28 m at 848x480) or above
   ``max_z_m`` is 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class D435NoiseConfig:
    baseline_m: float = 0.050
    stereo_fx_px: float = 447.0
    sigma_disparity_px: float = 0.08
    quantum_m: float = 0.001
    edge_abs_m: float = 0.02
    edge_rel: float = 0.03
    edge_dilate_px: int = 1
    stereo_shadow: bool = True
    shadow_max_px: int = 24
    transparent_dropout: float = 0.9
    speckle_prob: float = 0.002
    blob_px: int = 4
    min_z_m: float = 0.28
    max_z_m: float = 6.0

    def sigma_m(self, z) -> np.ndarray:
        """Axial noise standard deviation (m) at depth z (m)."""
        z = np.asarray(z, dtype=np.float64)
        return z * z * self.sigma_disparity_px / (self.stereo_fx_px * self.baseline_m)


def edge_mask(depth: np.ndarray, abs_m: float, rel: float, dilate_px: int = 1) -> np.ndarray:
    """Pixels next to a depth discontinuity (either side), dilated by ``dilate_px``."""
    z = depth.astype(np.float64)
    m = np.zeros(z.shape, dtype=bool)
    for axis in (0, 1):
        d = np.abs(np.diff(z, axis=axis))
        zmax = np.maximum(z[1:] if axis == 0 else z[:, 1:], z[:-1] if axis == 0 else z[:, :-1])
        jump = d > np.maximum(abs_m, rel * zmax)
        if axis == 0:
            m[1:] |= jump
            m[:-1] |= jump
        else:
            m[:, 1:] |= jump
            m[:, :-1] |= jump
    for _ in range(int(dilate_px)):
        g = m.copy()
        g[1:] |= m[:-1]
        g[:-1] |= m[1:]
        g[:, 1:] |= m[:, :-1]
        g[:, :-1] |= m[:, 1:]
        m = g
    return m


def stereo_shadow_mask(depth: np.ndarray, fx_px: float, baseline_m: float, max_px: int) -> np.ndarray:
    """Pixels seen by the left imager but hidden from the right one by a nearer surface."""
    z = depth.astype(np.float64)
    valid = z > 0
    disp = np.where(valid, fx_px * baseline_m / np.where(valid, z, 1.0), 0.0)
    shadow = np.zeros(z.shape, dtype=bool)
    W = z.shape[1]
    for k in range(1, int(max_px) + 1):
        if k >= W:
            break
        # pixel u is covered by pixel u + k when disp[u + k] - disp[u] >= k
        shadow[:, : W - k] |= (disp[:, k:] - disp[:, : W - k]) >= k
    return shadow & valid


def _blobs(shape, p: float, blob_px: int, rng: np.random.Generator) -> np.ndarray:
    """Random mask of square blobs (side ``blob_px``) each set with probability p."""
    b = max(1, int(blob_px))
    h, w = -(-shape[0] // b), -(-shape[1] // b)
    low = rng.random((h, w)) < p
    return np.repeat(np.repeat(low, b, axis=0), b, axis=1)[: shape[0], : shape[1]]


def add_d435_noise(
    depth_m: np.ndarray,
    rng: np.random.Generator,
    *,
    fx_px: float,
    transparent_mask: np.ndarray | None = None,
    config: D435NoiseConfig | None = None,
) -> np.ndarray:
    """Noisy copy (float32 metres, 0 = no depth) of a clean z-depth image (H, W).

    ``fx_px`` is the focal length of *this* image (for the stereo shadow width);
    ``transparent_mask`` (H, W) bool marks pixels of transparent/reflective objects.
    """
    cfg = config or D435NoiseConfig()
    z = np.asarray(depth_m, dtype=np.float64)
    if z.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {z.shape}")
    holes = z <= 0
    holes |= edge_mask(z, cfg.edge_abs_m, cfg.edge_rel, cfg.edge_dilate_px)
    if cfg.stereo_shadow:
        holes |= stereo_shadow_mask(z, fx_px, cfg.baseline_m, cfg.shadow_max_px)
    noisy = z + rng.standard_normal(z.shape) * cfg.sigma_m(z)
    if cfg.quantum_m > 0:
        noisy = np.round(noisy / cfg.quantum_m) * cfg.quantum_m
    if transparent_mask is not None and cfg.transparent_dropout > 0:
        tm = np.asarray(transparent_mask, dtype=bool)
        if tm.shape != z.shape:
            raise ValueError(f"transparent_mask shape {tm.shape} != depth shape {z.shape}")
        holes |= tm & _blobs(z.shape, cfg.transparent_dropout, cfg.blob_px, rng)
    if cfg.speckle_prob > 0:
        holes |= _blobs(z.shape, cfg.speckle_prob, cfg.blob_px, rng)
    holes |= (noisy < cfg.min_z_m) | (noisy > cfg.max_z_m)
    noisy[holes] = 0.0
    return noisy.astype(np.float32)


__all__ = ["D435NoiseConfig", "add_d435_noise", "edge_mask", "stereo_shadow_mask"]
