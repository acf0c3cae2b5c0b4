# E2-E4 (SPEC §3): 100 epochs, one-step MSE then 8-step rollout MSE. The split of the 100
# epochs (70 + 30) is ours: the paper does not give it.
stages:
  - {name: one_step, epochs: 70, train: [all], loss: {mse: 1.0}, horizon: 1}
  - {name: rollout, epochs: 30, train: [all], loss: {rollout: 1.0}, horizon: 8}
