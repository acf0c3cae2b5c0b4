# @package _global_
# E6: operator data model. Hypothesis: an FNO history encoder with 50-step rollout training drifts less than E2.
defaults:
  - override /model/encoder: fno
  - override /schedule: operator
name: E6
