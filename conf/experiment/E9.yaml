# @package _global_
# E9: E5 plus rollout fine-tuning, as E8 is to E7 (issue #15).
# Hypothesis: E5's residual is trained on one-step and 8-step (0.16 s) losses only, so
# nothing penalises the slow drift that makes its rollout position worse than the prior's
# (E1); 10 epochs of 250-step (5 s) rollout loss on E5's converged weights cut that drift
# without giving up E5's one-step lead. The variance head is not trained (the rollout loss
# gives it no gradient); the post-hoc calibration is refitted on val after training.
# Needs init_from=E5_RUN_DIR (a trained E5 run folder or its checkpoint), or the folder of an
# E5 sweep: then each seed starts from the E5 run of the same seed.
defaults:
  - override /model/physics: c172x_linear
  - override /model/encoder: gru
  - override /model/gate: sigmoid
  - override /model/uncertainty: gaussian
  - override /schedule: finetune
name: E9
init_required: E5   # init_from=E5_RUN_DIR is mandatory
