# tamma-exp eval policy.path=RUN/train/checkpoints/last/pretrained_model [env=...] [key=value ...]
#
# Keys are LeRobot's EvalPipelineConfig fields; policy.path is the checkpoint and the other policy.*
# keys override the checkpoint's config (null: keep the checkpoint's value), exactly like
# `lerobot-eval --policy.path=... --policy.num_inference_steps=4`.
# Sweep inference settings of one checkpoint: tamma-exp eval -m policy.path=... policy.num_inference_steps=1,4,10
defaults:
  - env: metaworld_pc
  - _self_

policy:
  path: ???
  device: null                # null: the checkpoint's device, falling back to what is available
  num_inference_steps: null   # DP3: DDIM steps at inference
  n_action_steps: null        # DP3: actions executed per inference
  inference_dtype: null       # DP3: auto | float32 | bfloat16
  inference_backend: null     # DP3: auto | eager | torchscript
eval:
  n_episodes: 20
  batch_size: 10
  use_async_envs: false
seed: 1000                    # first episode seed (demos are recorded from seed 0)
output_dir: ${hydra:runtime.output_dir}/eval

hydra:
  job:
    name: eval
  run:
    dir: runs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: runs/sweeps/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  callbacks:
    sweep_summary:
      _target_: tamma_lerobot.experiments.summary.SweepSummaryCallback
