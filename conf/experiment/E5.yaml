# @package _global_
# E5: full U-STAR-PIML. Hypothesis: E4's one-step RMSE or better, with calibrated intervals.
defaults:
  - override /model/physics: c172x_linear
  - override /model/encoder: gru
  - override /model/gate: sigmoid
  - override /model/uncertainty: gaussian
  - override /schedule: six_stage
name: E5
