"""DP3 speed on this machine: inference ms per action chunk (batch 1, 10 DDIM steps), training
seconds per step, peak memory; against baselines measured in the same run.

Baselines, same process, same threads:
- "stock": our DP3 with the inference fast paths switched off (stock ``nn.Conv1d``/
  ``nn.ConvTranspose1d``, the condition recomputed at every DDIM step), i.e. what a plain PyTorch
  port of the reference code does (the glibc heap setting stays on: it does not affect inference);
- LeRobot's built-in ``diffusion`` policy (image-based) with the same horizon, 10 DDIM steps.

    python benchmarks/bench_dp3_speed.py [--repeats 15] [--no-write] [--skip-full]

Writes the section between ``<!-- bench_dp3_speed:start/end -->`` in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import resource
import statistics
import time

import torch

from docsection import write_section
from lerobot.configs import FeatureType, PolicyFeature
from tamma_lerobot.policies.dp3 import DP3Config, DP3Policy
from tamma_lerobot.policies.dp3 import modeling_dp3 as m



def dp3(preset: str, n_points: int = 512, **kw) -> DP3Policy:
    kw.setdefault("inference_dtype", "float32")
    kw.setdefault("inference_backend", "eager")
    cfg = DP3Config(
        preset=preset,
        device="cpu",
        input_features={
            "observation.pointcloud": PolicyFeature(FeatureType.STATE, (n_points, 3)),
            "observation.state": PolicyFeature(FeatureType.STATE, (9,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (4,))},
        **kw,
    )
    return DP3Policy(cfg)


@contextlib.contextmanager
def stock_modules():
    """Disable our fast paths: stock conv forwards and per-step condition recomputation."""
    saved = (m.Conv1d.forward, m.ConvTranspose1d.forward)
    m.Conv1d.forward = torch.nn.Conv1d.forward
    m.ConvTranspose1d.forward = torch.nn.ConvTranspose1d.forward
    orig_gen = m.DP3Policy.generate_actions

    def per_step_generate(self, points, state, noise=None):
        model = self.inference_model
        c = self.config
        g = model.global_condition(points, state)
        sample = noise if noise is not None else torch.randn(points.shape[0], c.horizon, 4)
        self.noise_scheduler.set_timesteps(c.num_inference_steps)
        for t in self.noise_scheduler.timesteps:
            sample = self.noise_scheduler.step(model.unet(sample, t.reshape(1), g), t, sample).prev_sample
        return sample

    m.DP3Policy.generate_actions = per_step_generate
    try:
        yield
    finally:
        m.Conv1d.forward, m.ConvTranspose1d.forward = saved
        m.DP3Policy.generate_actions = orig_gen


def median_ms(fn, repeats: int, warmup: int = 2) -> tuple[float, float]:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t) * 1e3)
    ts.sort()
    return statistics.median(ts), ts[min(len(ts) - 1, int(0.95 * len(ts)))]


def inference(policy, n_points=512, repeats=15):
    policy.eval()
    batch = {"observation.pointcloud": torch.randn(1, n_points, 3), "observation.state": torch.randn(1, 9)}

    def once():
        policy.reset()
        with torch.inference_mode():
            policy.predict_action_chunk(batch)

    return median_ms(once, repeats)


def train_step(policy, batch_size, n_points=512, repeats=4):
    policy.train()
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=1e-4)
    batch = {
        "observation.pointcloud": torch.randn(batch_size, 2, n_points, 3),
        "observation.state": torch.randn(batch_size, 2, 9),
        "action": torch.randn(batch_size, 16, 4),
    }

    def once():
        loss, _ = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        policy.update()

    ms, p95 = median_ms(once, repeats, warmup=1)
    return ms / 1e3, p95 / 1e3


def diffusion_inference(repeats=15):
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    cfg = DiffusionConfig(
        device="cpu",
        horizon=16,
        n_action_steps=8,
        noise_scheduler_type="DDIM",
        num_inference_steps=10,
        pretrained_backbone_weights=None,
        down_dims=(128, 256, 384),
        input_features={
            "observation.image": PolicyFeature(FeatureType.VISUAL, (3, 128, 128)),
            "observation.state": PolicyFeature(FeatureType.STATE, (9,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (4,))},
    )
    policy = DiffusionPolicy(cfg).eval()
    batch = {"observation.image": torch.rand(1, 3, 128, 128), "observation.state": torch.randn(1, 9)}

    def once():
        policy.reset()
        with torch.inference_mode():
            policy.select_action(dict(batch))

    return median_ms(once, repeats)


def peak_rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--skip-full", action="store_true")
    args = ap.parse_args()
    torch.manual_seed(0)
    rows = []

    simple = dp3("simple")
    with stock_modules():
        base_ms, base_p95 = inference(simple, repeats=args.repeats)
    rows.append(("Simple DP3, stock PyTorch modules (baseline)", base_ms, base_p95, ""))
    ours_ms, ours_p95 = inference(simple, repeats=args.repeats)
    rows.append(("Simple DP3, ours fp32", ours_ms, ours_p95, f"{base_ms / ours_ms:.2f}x vs stock"))
    bf = dp3("simple", inference_dtype="bfloat16")
    bf.load_state_dict(simple.state_dict())
    bf_ms, bf_p95 = inference(bf, repeats=args.repeats)
    rows.append(("Simple DP3, ours bf16 weights", bf_ms, bf_p95, f"{base_ms / bf_ms:.2f}x vs stock"))
    for dtype in ("float32", "bfloat16"):
        ts = dp3("simple", inference_dtype=dtype, inference_backend="torchscript")
        ts.load_state_dict(simple.state_dict())
        t_ms, t_p95 = inference(ts, repeats=args.repeats)
        rows.append((f"Simple DP3, ours {dtype} + TorchScript", t_ms, t_p95, f"{base_ms / t_ms:.2f}x vs stock"))
    auto = dp3("simple", inference_dtype="auto", inference_backend="auto")
    auto.load_state_dict(simple.state_dict())
    a_ms, a_p95 = inference(auto, repeats=args.repeats)
    resolved = m.resolve_inference("auto", "auto", torch.device("cpu"))
    rows.append((f"Simple DP3, ours default (auto: {str(resolved[0]).removeprefix('torch.')} + {resolved[1]})",
                 a_ms, a_p95, f"{base_ms / a_ms:.2f}x vs stock"))
    try:
        d_ms, d_p95 = diffusion_inference(args.repeats)
        rows.append(("LeRobot diffusion (image, 128/256/384, DDIM 10)", d_ms, d_p95, f"{d_ms / ours_ms:.2f}x ours' time"))
    except Exception as e:  # diffusers missing, etc.
        rows.append((f"LeRobot diffusion: not measured ({type(e).__name__})", float("nan"), float("nan"), ""))
    if not args.skip_full:
        full = dp3("full", use_ema=True)
        f_ms, f_p95 = inference(full, repeats=max(3, args.repeats // 5))
        rows.append(("Full DP3 (255 M), ours fp32", f_ms, f_p95, ""))

    train_rows = []
    from tamma_lerobot.policies.dp3 import cpu_memory

    ours_s, ours_s95 = train_step(dp3("simple"), 128)
    train_rows.append(("Simple DP3, batch 128, ours", ours_s, ours_s95))
    if not args.skip_full:
        fs, fs95 = train_step(dp3("full"), 32, repeats=2)
        train_rows.append(("Full DP3, batch 32, ours", fs, fs95))

    machine = f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, torch {torch.__version__}, {torch.get_num_threads()} threads"
    try:
        model = [ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")][0]
        machine = f"{model}; " + machine
    except (OSError, IndexError):
        pass
    lines = [
        "## DP3 speed",
        "",
        f"`python benchmarks/bench_dp3_speed.py --repeats {args.repeats}`. Machine: {machine}. "
        f"glibc heap tuning active: {cpu_memory._done}. Peak RSS of the run: {peak_rss_gb():.1f} GB.",
        "",
        "Inference, one action chunk (batch 1, 512 points, 10 DDIM steps, EMA weights):",
        "",
        "| model | median ms | p95 ms | ratio |",
        "|---|---:|---:|---|",
        *[f"| {n} | {a:.1f} | {b:.1f} | {r} |" for n, a, b, r in rows],
        "",
        "Authors' code on this kind of machine (../shared/notes): Simple DP3 48 ms (512 points), full 1066 ms. "
        "Target for Simple DP3: <= 25 ms.",
        "",
        "Training step (forward, backward, AdamW, EMA update; synthetic batch, no data loading):",
        "",
        "| model | median s | p95 s |",
        "|---|---:|---:|",
        *[f"| {n} | {a:.2f} | {b:.2f} |" for n, a, b in train_rows],
        "",
        "Authors' code: Simple DP3 0.90 s at batch 128, full 5.9 s at batch 32. Target for Simple DP3: <= 0.6 s.",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        write_section("bench_dp3_speed", text)


if __name__ == "__main__":
    main()
