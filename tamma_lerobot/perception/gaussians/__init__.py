"""3D Gaussian splatting in plain PyTorch (CPU or CUDA), for TaMMa's scene memory.

- ``rasterize(...)``: the entry point (tiled, differentiable; ``backend="gsplat"`` on CUDA when
  gsplat is installed); ``rasterize_dense(...)``: the pixels x Gaussians reference it is tested
  against.
- ``GaussianModel``: the parameters, ``from_views`` initialisation from posed RGB-D views.
- ``fit`` / ``evaluate``: 3DGS training (L1 + D-SSIM + depth L1) and held-out metrics.
- ``DefaultStrategy``: densification and pruning, separate from the renderer.
"""

from .losses import depth_l1, photometric_loss, psnr, ssim
from .model import GaussianModel, GaussianModelError
from .rasterizer import (
    DEFAULT_K_CAP,
    RasterizerError,
    project_gaussians,
    quat_multiply,
    quat_to_rotmat,
    rasterize,
    rasterize_dense,
    rotmat_to_quat,
)
from .strategy import DefaultStrategy
from .trainer import FitReport, LearningRates, evaluate, fit

__all__ = [
    "DEFAULT_K_CAP",
    "DefaultStrategy",
    "FitReport",
    "GaussianModel",
    "GaussianModelError",
    "LearningRates",
    "RasterizerError",
    "depth_l1",
    "evaluate",
    "fit",
    "photometric_loss",
    "project_gaussians",
    "psnr",
    "quat_multiply",
    "quat_to_rotmat",
    "rasterize",
    "rasterize_dense",
    "rotmat_to_quat",
    "ssim",
]
