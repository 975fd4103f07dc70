"""Photometric and depth losses of 3DGS training, and the metrics reported on held-out views."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def _gauss_window(size: int, sigma: float, channels: int, device, dtype) -> torch.Tensor:
    x = torch.arange(size, device=device, dtype=dtype) - (size - 1) / 2
    g = torch.exp(-(x**2) / (2 * sigma**2))
    g = g / g.sum()
    return (g[:, None] @ g[None, :]).expand(channels, 1, size, size).contiguous()


def ssim(img: torch.Tensor, ref: torch.Tensor, window: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """Mean SSIM of two (H, W, C) images in [0, 1] (3DGS's: 11x11 Gaussian window, sigma 1.5, zero
    padding, C1 = 0.01^2, C2 = 0.03^2)."""
    x = img.permute(2, 0, 1)[None]
    y = ref.permute(2, 0, 1)[None]
    C = x.shape[1]
    w = _gauss_window(window, sigma, C, x.device, x.dtype)
    pad = window // 2
    mu_x = F.conv2d(x, w, padding=pad, groups=C)
    mu_y = F.conv2d(y, w, padding=pad, groups=C)
    sxx = F.conv2d(x * x, w, padding=pad, groups=C) - mu_x**2
    syy = F.conv2d(y * y, w, padding=pad, groups=C) - mu_y**2
    sxy = F.conv2d(x * y, w, padding=pad, groups=C) - mu_x * mu_y
    c1, c2 = 0.01**2, 0.03**2
    s = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x**2 + mu_y**2 + c1) * (sxx + syy + c2))
    return s.mean()


def l1(img: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    return (img - ref).abs().mean()


def photometric_loss(img: torch.Tensor, ref: torch.Tensor, l1_weight: float = 0.8,
                     dssim_weight: float = 0.2) -> torch.Tensor:
    """3DGS's ``(1 - lambda) L1 + lambda (1 - SSIM)`` with lambda = ``dssim_weight`` (the paper's
    0.8 L1 + 0.2 D-SSIM; "D-SSIM" here is 1 - SSIM, as in the 3DGS code)."""
    return l1_weight * l1(img, ref) + dssim_weight * (1.0 - ssim(img, ref))


def depth_l1(depth: torch.Tensor, ref: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean |depth - ref| over ``valid`` pixels (0 if there are none)."""
    n = valid.sum()
    if int(n) == 0:
        return depth.sum() * 0.0
    return (depth - ref).abs()[valid].mean()


def psnr(img: torch.Tensor, ref: torch.Tensor) -> float:
    """PSNR in dB of images in [0, 1] (clamped)."""
    mse = float(((img.clamp(0, 1) - ref) ** 2).mean())
    return 10.0 * math.log10(1.0 / max(mse, 1e-12))
