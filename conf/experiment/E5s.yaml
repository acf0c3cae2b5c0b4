# @package _global_
# E5s: E5 with the stateful GRU encoder (model/encoder=gru_stateful). Hypothesis: E5's
# one-step RMSE (the same GRU pass over the window) and PICP95 within seed noise, a rollout
# position / 20 s RMSE no worse, and rollout training and evaluation several times faster,
# because a K-step rollout costs H + K GRU steps instead of H K.
defaults:
  - override /model/physics: c172x_linear
  - override /model/encoder: gru_stateful
  - override /model/gate: sigmoid
  - override /model/uncertainty: gaussian
  - override /schedule: six_stage
name: E5s
