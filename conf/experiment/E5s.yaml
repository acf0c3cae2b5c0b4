# @package _global_
# E5s: E5 with the stateful GRU encoder (model/encoder=gru_stateful), its history in the
# increment frame (each sample against its predecessor). Hypothesis: one-step RMSE and PICP95
# within seed noise of E5's (one GRU pass over the window, in another representation of the
# same samples), rollout position and 20 s RMSE no worse (no input leaves its training range
# along a rollout, unlike the start-sample frame of the first version), and training and
# evaluation several times faster (a K-step rollout costs H + K GRU steps instead of H K).
defaults:
  - override /model/physics: c172x_linear
  - override /model/encoder: gru_stateful
  - override /model/gate: sigmoid
  - override /model/uncertainty: gaussian
  - override /schedule: six_stage
name: E5s
