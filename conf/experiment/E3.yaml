# @package _global_
# E3: physics + residual. Hypothesis: E2's one-step accuracy with less rollout drift.
defaults:
  - override /model/physics: c172x_linear
  - override /model/encoder: gru
  - override /schedule: two_stage
name: E3
