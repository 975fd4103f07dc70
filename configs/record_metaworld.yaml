# tamma-exp record-metaworld [task=...] [n_episodes=...] [root=...]
#
# Scripted-expert MetaWorld demos with DP3 point clouds (the keys are the keyword arguments of
# tamma_lerobot.datasets.record_metaworld.record_metaworld, what tamma-record-metaworld calls).
# Only successful episodes are kept; episode i of the attempts uses seed seed+i.
task: door-open-v3
n_episodes: 10
root: data/metaworld_${task}  # must not exist (or be empty) unless overwrite=true
repo_id: null                 # null: local/metaworld_<task>
seed: 0
n_points: 512                 # must match env.n_points at evaluation
max_attempts: null            # null: 3 x n_episodes
fps: 80
video: true                   # the RGB video; DP3 does not read it (video=false records faster)
overwrite: false
post_success_steps: 10
episode_length: 200
camera_name: corner2
render_size: 256
progress: true

hydra:
  job:
    name: record_metaworld
  run:
    dir: runs/record/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: runs/sweeps/record/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
