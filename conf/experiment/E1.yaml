# @package _global_
# E1: physics only. Hypothesis: the compact prior alone is ~20x worse than learned models.
defaults:
  - override /model/physics: c172x_linear
  - override /schedule: none
name: E1
train: false
