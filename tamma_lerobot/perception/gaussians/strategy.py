"""Densification and pruning, kept apart from the renderer and the model (as in gsplat): a
``Strategy`` reads the rendering's ``info`` after each backward pass and edits the model's
parameters and the optimiser's state in place when it decides to.

``DefaultStrategy`` is 3DGS's adaptive density control:

- Accumulate, per Gaussian, the norm of the view-space positional gradient (the gradient of the loss
  w.r.t. its projected pixel centre, converted to NDC units by multiplying by (W/2, H/2), as gsplat
  does) over the steps where it was visible.
- Every ``refine_every`` steps between ``refine_start`` and ``refine_stop``: Gaussians whose mean
  gradient exceeds ``grad_threshold`` are cloned when small (largest scale <= ``grow_scale3d`` x
  the scene scale) and split in two when large (samples from the Gaussian, scales / 1.6); then
  Gaussians with opacity < ``prune_opacity`` are removed, and, once an opacity reset has happened,
  those larger than ``prune_scale3d`` x the scene scale.
- Every ``reset_every`` steps: opacities are clamped to 2 x ``prune_opacity`` (and their Adam
  moments zeroed).

Thresholds are in 3DGS's units: ``grad_threshold = 2e-4`` in NDC is what 3DGS and gsplat use. NDC
gradients do not change with the image resolution (a Gaussian's pixel footprint grows with W^2, its
pixel gradient shrinks with 1/W, the NDC conversion multiplies by W/2), so the same threshold holds at
160x120. The paper's "0.01" cannot be checked against its code (none is public); pass
``grad_threshold`` to use another value. New Gaussians inherit instance and subscene labels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from .model import BUFFER_NAMES, PARAM_NAMES, GaussianModel
from .rasterizer import quat_to_rotmat


def _edit(model: GaussianModel, optimizer: torch.optim.Optimizer | None, fn_tensor, fn_state) -> None:
    """Replace every per-Gaussian tensor ``t`` of ``model`` by ``fn_tensor(name, t)`` and every Adam
    moment ``s`` of a parameter by ``fn_state(name, s)``."""
    for name in PARAM_NAMES:
        old = getattr(model, name)
        new = nn.Parameter(fn_tensor(name, old.detach()), requires_grad=old.requires_grad)
        if optimizer is not None:
            for group in optimizer.param_groups:
                for i, p in enumerate(group["params"]):
                    if p is old:
                        group["params"][i] = new
                        st = optimizer.state.pop(old, None)
                        if st:
                            optimizer.state[new] = {k: (fn_state(name, v) if torch.is_tensor(v) and v.ndim > 0 else v)
                                                    for k, v in st.items()}
        setattr(model, name, new)
    for name in BUFFER_NAMES:
        setattr(model, name, fn_tensor(name, getattr(model, name)))


def duplicate(model: GaussianModel, optimizer, mask: torch.Tensor) -> int:
    """Clone the Gaussians where ``mask``: identical copies appended (zero Adam moments)."""
    k = int(mask.sum())
    if k:
        _edit(model, optimizer, lambda n, t: torch.cat([t, t[mask]]),
              lambda n, s: torch.cat([s, torch.zeros_like(s[mask])]))
    return k


def split(model: GaussianModel, optimizer, mask: torch.Tensor, factor: float = 1.6, generator=None) -> int:
    """Replace each Gaussian where ``mask`` by two samples drawn from it with scales / ``factor``."""
    k = int(mask.sum())
    if not k:
        return 0
    with torch.no_grad():
        R = quat_to_rotmat(model.quats[mask])
        s = torch.exp(model.log_scales[mask])
        noise = torch.randn((2, k, 3), generator=generator, dtype=s.dtype).to(s.device)
        new_means = (model.means[mask][None] + torch.einsum("kij,bkj->bki", R, s[None] * noise)).reshape(2 * k, 3)
    keep = ~mask

    def fn(name, t):
        rep = t[mask].repeat(2, *([1] * (t.ndim - 1)))
        if name == "means":
            rep = new_means
        elif name == "log_scales":
            rep = rep - math.log(factor)
        return torch.cat([t[keep], rep])

    _edit(model, optimizer, fn, lambda n, st: torch.cat([st[keep], torch.zeros_like(st[mask]).repeat(2, *([1] * (st.ndim - 1)))]))
    return k


def remove(model: GaussianModel, optimizer, mask: torch.Tensor) -> int:
    k = int(mask.sum())
    if k:
        keep = ~mask
        _edit(model, optimizer, lambda n, t: t[keep], lambda n, s: s[keep])
    return k


def reset_opacity(model: GaussianModel, optimizer, value: float) -> None:
    cap = math.log(value / (1 - value))

    def fn(name, t):
        return t.clamp(max=cap) if name == "opacity_logits" else t

    _edit(model, optimizer, fn, lambda n, s: torch.zeros_like(s) if n == "opacity_logits" else s)


@dataclass
class DefaultStrategy:
    grad_threshold: float = 2e-4
    refine_start: int = 100
    refine_stop: int = 15_000
    refine_every: int = 100
    reset_every: int = 1000
    prune_opacity: float = 0.005
    grow_scale3d: float = 0.01
    prune_scale3d: float = 0.1
    split_factor: float = 1.6
    max_gaussians: int | None = None
    seed: int = 0

    def initialize_state(self, model: GaussianModel) -> dict:
        n = len(model)
        return {"grad2d": torch.zeros(n, device=model.device), "count": torch.zeros(n, device=model.device),
                "generator": torch.Generator().manual_seed(self.seed), "events": []}

    def step_pre_backward(self, info: dict) -> None:
        if info["means2d"].requires_grad:
            info["means2d"].retain_grad()

    def step_post_backward(self, model: GaussianModel, optimizer, state: dict, info: dict, step: int,
                           scene_scale: float, n_trainable: int | None = None) -> dict | None:
        """Update the statistics with this step's gradients (the first ``n_trainable`` entries of
        ``info`` are ``model``'s Gaussians); refine and reset when due. Returns the counts of a
        refinement when one happened."""
        n = len(model) if n_trainable is None else n_trainable
        g = info["means2d"].grad
        if g is not None and step < self.refine_stop:
            g = g[:n].detach()
            g = torch.stack([g[:, 0] * info["width"] / 2, g[:, 1] * info["height"] / 2], -1).norm(dim=-1)
            vis = info["visible"][:n]
            state["grad2d"][vis] += g[vis]
            state["count"][vis] += 1
        event = None
        if self.refine_start <= step < self.refine_stop and step > 0 and step % self.refine_every == 0:
            event = self.refine(model, optimizer, state, step, scene_scale)
        if self.reset_every and step > 0 and step % self.reset_every == 0:
            reset_opacity(model, optimizer, 2 * self.prune_opacity)
        return event

    def refine(self, model: GaussianModel, optimizer, state: dict, step: int, scene_scale: float) -> dict:
        avg = state["grad2d"] / state["count"].clamp_min(1)
        high = avg > self.grad_threshold
        with torch.no_grad():
            smax = torch.exp(model.log_scales).max(-1).values
        small = smax <= self.grow_scale3d * scene_scale
        clone_m, split_m = high & small, high & ~small
        if self.max_gaussians is not None:
            room = max(0, self.max_gaussians - len(model))
            want = int(clone_m.sum() + split_m.sum())
            if want > room:
                top = torch.topk(torch.where(high, avg, torch.full_like(avg, -1.0)), room).indices
                allowed = torch.zeros_like(high)
                allowed[top] = True
                clone_m, split_m = clone_m & allowed, split_m & allowed
        n_clone = duplicate(model, optimizer, clone_m)
        split_m = torch.cat([split_m, torch.zeros(n_clone, dtype=torch.bool, device=split_m.device)])
        n_split = split(model, optimizer, split_m, self.split_factor, state["generator"])
        with torch.no_grad():
            prune = torch.sigmoid(model.opacity_logits) < self.prune_opacity
            if self.reset_every and step > self.reset_every:
                prune |= torch.exp(model.log_scales).max(-1).values > self.prune_scale3d * scene_scale
        n_prune = remove(model, optimizer, prune)
        state["grad2d"] = torch.zeros(len(model), device=model.device)
        state["count"] = torch.zeros(len(model), device=model.device)
        ev = {"step": step, "cloned": n_clone, "split": n_split, "pruned": n_prune, "n": len(model)}
        state["events"].append(ev)
        return ev
