# tamma-exp record [robot=...] [teleop=...] [dataset.key=value ...]
#
# Keys are LeRobot's RecordConfig fields, handed to lerobot-record's record(). The default records
# unattended demos on the simulated ARX5 desk (sim follower + scripted sim leader), as in the README.
# Then: tamma-add-pointclouds --root <dataset.root> ... and tamma-exp train dataset=arx5_desk_drawer.
defaults:
  - robot: arx5_follower_sim
  - teleop: arx5_leader_sim
  - _self_

dataset:
  repo_id: local/desk_drawer
  root: data/desk_drawer      # must not exist yet
  single_task: close the drawer
  num_episodes: 20
  episode_time_s: 9
  reset_time_s: 0
  fps: 10
  push_to_hub: false          # LeRobot's default is true
display_data: false
play_sounds: false

hydra:
  job:
    name: record
  run:
    dir: runs/record/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: runs/sweeps/record/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
