# hydra/launcher=slurm: every run of a multirun becomes one Slurm job (hydra-submitit-launcher,
# submitit's SlurmExecutor; the jobs form one job array). The submitting command waits for the
# jobs, then writes the sweep summary.
#   tamma-exp train -m hydra/launcher=slurm hydra.launcher.partition=gpu seed=0,1,2
# One GPU per job by default. N GPUs in one job:
#   hydra.launcher.gpus_per_node=N hydra.launcher.cpus_per_task=<8N> experiment.num_processes=N
# (one Slurm task; the job starts N training processes with accelerate, batch_size is per GPU).
defaults:
  - submitit_slurm
  - _self_

timeout_min: 720              # 12 h; LeRobot checkpoints every save_freq steps, resume by hand (docs)
partition: null               # your cluster's GPU partition, e.g. hydra.launcher.partition=gpu
account: null
qos: null
nodes: 1
tasks_per_node: 1             # keep 1: multi-GPU runs start their processes themselves
gpus_per_node: 1
cpus_per_task: 8              # dataloader workers (num_workers=4) + the main process + headroom
mem_gb: 64
array_parallelism: 16         # at most this many runs of the sweep at once
signal_delay_s: 120
max_num_timeout: 0            # no automatic requeue: a requeued run would start over, not resume
setup:                        # run in the sbatch script before srun
  - export HF_HUB_OFFLINE=1   # compute nodes use local datasets; a wrong path must not become a hub lookup
  - export MUJOCO_GL=egl      # offscreen rendering for evaluation
additional_parameters: {}     # any other sbatch option, e.g. {mail-type: END, mail-user: you@lab.org}
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
