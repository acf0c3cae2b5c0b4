# @package _global_
# E5ss: E5s trained on sequences in its one-step stages (schedule.sequence=32, issue #11).
# Hypothesis: one GRU pass over a window's history and its next 32 samples scores 32
# teacher-forced one-step predictions, so a one-step step costs about 1/20 of E5s's encoder
# work for the same 256 targets; accuracy stays within E5s's seed noise, although the targets
# of a batch come from 8 stretches of 32 consecutive samples instead of 256 scattered windows
# (more correlated gradients), and the encoder learns from up to 81 samples of history, as
# the stateful rollouts it is evaluated in carry.
defaults:
  - override /model/physics: c172x_linear
  - override /model/encoder: gru_stateful
  - override /model/gate: sigmoid
  - override /model/uncertainty: gaussian
  - override /schedule: six_stage
name: E5ss
schedule:
  sequence: 32
