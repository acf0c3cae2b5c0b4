# @package _global_
# E8: operator rollout. Hypothesis: 250-step fine-tuning of E7 cuts long-horizon position drift.
# Needs init_from=E7_RUN_DIR (a trained E7 run folder or its checkpoint), or the folder of an
# E7 sweep: then each seed starts from the E7 run of the same seed.
defaults:
  - override /model/physics: c172x_linear
  - override /model/encoder: fno
  - override /schedule: finetune
name: E8
init_required: E7   # init_from=E7_RUN_DIR is mandatory
