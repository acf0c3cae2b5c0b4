# @package _global_
# E5sre: E5s whose rollouts re-encode the trailing window every 8 steps
# (model.net.encoder.reencode_every=8), so the GRU never runs more than 57 steps from a zero
# state, as in training (a 50-sample window and 7 fed-back steps of the 8-step stages).
# Training is E5s's (its 8-step rollouts never reach a re-encoding), so the weights are E5s's
# at the same seed; only the evaluation's rollouts differ. Hypothesis: rollout position and
# 20 s RMSE no worse than E5's (E5s's long-horizon loss is the hidden state drifting over
# runs longer than training showed it, docs/results.md "The stateful encoder (E5s)"), at a
# fraction of the window encoder's rollout cost. R = 8 was chosen among none, 8 and 50 on
# the val episodes (lowest multi-start 20 s RMSE over five seeds, 0.2547 against 50's
# 0.2551: a tie within seed noise), docs/results.md "Re-encoding E5s's rollouts".
defaults:
  - E5s
  - _self_
model:
  net:
    encoder:
      reencode_every: 8
name: E5sre
