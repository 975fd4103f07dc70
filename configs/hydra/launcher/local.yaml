# hydra/launcher=local: the same submitit machinery as hydra/launcher=slurm on this machine: each
# run is a subprocess and all runs start at once. Use it to try a sweep's configs before sending
# them to Slurm, or to run small sweeps in parallel.
#   tamma-exp train -m hydra/launcher=local seed=0,1
defaults:
  - submitit_local
  - _self_

timeout_min: 120
gpus_per_node: 0              # 0: CPU runs (CUDA_VISIBLE_DEVICES=""); 1: every run sees GPU 0
tasks_per_node: 1
# no %j here: submitit's local controller opens <folder>/<pid>_0_log.out before the submitting
# process has created the per-pid folder (a race that failed CI); one flat folder has no race.
submitit_folder: ${hydra.sweep.dir}/.submitit
