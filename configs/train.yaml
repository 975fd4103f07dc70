# tamma-exp train [group=option ...] [key=value ...]          (docs/experiments.md)
#
# Every key except `experiment` (and hydra's own) is a field of LeRobot's TrainPipelineConfig and
# reaches lerobot.scripts.lerobot_train.train() unchanged: `lerobot-train` given the same values
# trains the same checkpoint (tests/test_hydra_sweeps.py checks it bit for bit).
# Print the composed config: tamma-exp train --cfg job [overrides]
defaults:
  - policy: dp3_simple        # dp3_simple (7.4 M, CPU-friendly) | dp3_full (255 M, the reference U-Net)
  - dataset: metaworld_door_open
  - env: null                 # metaworld_pc | arx5_desk: evaluate the last checkpoint with lerobot-eval
  - _self_

steps: 1500
batch_size: 128               # per process: the global batch is batch_size x experiment.num_processes
num_workers: 4
seed: 0                       # model init, data order (LeRobot's default is 1000)
log_freq: 50
save_freq: 20000              # a checkpoint every save_freq steps and always after the last one
env_eval_freq: 0              # LeRobot's in-training env eval (no eval_info.json); we evaluate after training
output_dir: ${hydra:runtime.output_dir}/train
eval:                         # used by the evaluation after training (and by LeRobot's env_eval_freq)
  n_episodes: 20
  batch_size: 10
  use_async_envs: false
wandb:
  enable: false

experiment:                   # ours; removed before LeRobot sees the config
  eval_after_train: true      # with an env: lerobot-eval on checkpoints/last -> <run>/eval/eval_info.json
  eval_seed: 1000             # first episode seed of that evaluation (demos are recorded from seed 0)
  num_processes: 1            # >1: the same training under `accelerate launch` (DDP), one process per GPU
  accelerate_args: []         # extra `accelerate launch` flags, e.g. ["--gpu_ids=0,1"]

hydra:
  job:
    name: train
  run:
    dir: runs/train/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: runs/sweeps/train/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  callbacks:
    sweep_summary:            # summary.md + summary.csv in the sweep dir when a multirun ends
      _target_: tamma_lerobot.experiments.summary.SweepSummaryCallback
