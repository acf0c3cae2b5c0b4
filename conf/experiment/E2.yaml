# @package _global_
# E2: data driven. Hypothesis: a GRU on the history alone predicts the next state well.
defaults:
  - override /model/encoder: gru
  - override /schedule: two_stage
name: E2
