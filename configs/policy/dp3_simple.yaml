# Simple DP3 (preset=simple: 128/256/384 U-Net, one residual block per level, 7.4 M parameters):
# the one to train on a CPU. Everything else as dp3_full.
defaults:
  - dp3_full
  - _self_

preset: simple
