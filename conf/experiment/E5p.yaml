# @package _global_
# E5p: E5 with its derivative pulled toward the physics prior (model.prior_penalty, issue #15).
# Hypothesis: E5 loses to the bare prior E1 at 20 s and on rollout position because its
# residual perturbs the slow longitudinal (phugoid) mode: its 20 s forward-speed error is
# 1.8 m/s against E1's 1.0. A ridge pull of lambda F + g r toward F shrinks every learned
# correction by about 1 / (1 + weight), most where the data constrain it least, and so keeps
# the prior's phugoid. On E5's trained weights (seed 42) the deviation term is about 0.045
# against a one-step loss of 0.0011 (train windows), so 0.1 should cost about 15 % of the
# one-step RMSE; model.prior_penalty=1.0 halves the corrections: the other end of the trade.
defaults:
  - override /model/physics: c172x_linear
  - override /model/encoder: gru
  - override /model/gate: sigmoid
  - override /model/uncertainty: gaussian
  - override /schedule: six_stage
name: E5p
model:
  prior_penalty: 0.1
