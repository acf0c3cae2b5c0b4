# @package _global_
# E4: gated fusion. Hypothesis: a state-dependent gate keeps E3's accuracy and adapts under shift.
defaults:
  - override /model/physics: c172x_linear
  - override /model/encoder: gru
  - override /model/gate: sigmoid
  - override /schedule: two_stage
name: E4
