# The README's main job: settings for `tamma-demo` (scripts/demo.sh).
# Override any value on the command line: scripts/demo.sh train.steps=300 task=reach-v3
task: door-open-v3
repo_id: local/metaworld_door-open-v3
n_points: 512
out: runs/demo

record:
  episodes: 10
  seed: 0
  post_success_steps: 200   # whole 200-step episodes, as the DP3 authors record (10: stop soon after success)

train:
  preset: simple          # Simple DP3 (7.4 M parameters); "full" is the 255 M reference U-Net
  device: cpu             # "cuda" where available
  steps: 1500
  batch_size: 128
  scheduler_decay_steps: 48000  # the reference's cosine over 3000 epochs of these demos (null: over `steps`)
  num_workers: 0
  log_freq: 50
  seed: 0
  num_inference_steps: 10

eval:
  episodes: 20
  batch_size: 10
  seed: 1000              # unseen seeds: demos use seeds 0..

rerun:
  enabled: true
