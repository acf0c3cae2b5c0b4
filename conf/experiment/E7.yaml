# @package _global_
# E7: operator residual. Hypothesis: E3's physics residual with the FNO encoder and 50-step training.
defaults:
  - override /model/physics: c172x_linear
  - override /model/encoder: fno
  - override /schedule: operator
name: E7
