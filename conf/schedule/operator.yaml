# E6-E7 (SPEC §3): 45 epochs with 50-step rollout training. A 15-epoch one-step warm-up
# precedes the 50-step stage (ours: the paper does not split the 45 epochs).
stages:
  - {name: one_step, epochs: 15, train: [all], loss: {mse: 1.0}, horizon: 1}
  - {name: rollout50, epochs: 30, train: [all], loss: {rollout: 1.0}, horizon: 50}
