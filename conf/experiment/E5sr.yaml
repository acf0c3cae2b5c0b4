# @package _global_
# E5sr: E5ss whose rollout stages (3, 4 and 6) begin their rollouts along sequences too
# (schedule.rollout_starts=16, docs/training.md). Hypothesis: one teacher-forced GRU pass
# over a window's history and its next 15 samples begins 16 rollouts, so the 50-sample
# encoder pass of every rollout (about 40 % of an 8-step step) shrinks 16-fold and the
# rollout stages run about 2x faster; accuracy stays within seed noise of E5ss's, although a
# batch's 256 rollouts now start at 16 consecutive samples of 16 windows instead of 256
# scattered ones (more correlated gradients), with histories of 50 to 65 samples.
defaults:
  - override /model/physics: c172x_linear
  - override /model/encoder: gru_stateful
  - override /model/gate: sigmoid
  - override /model/uncertainty: gaussian
  - override /schedule: six_stage
name: E5sr
schedule:
  sequence: 32
  rollout_starts: 16
