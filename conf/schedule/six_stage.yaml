# E5 (SPEC §3.1): six stages, 60/80/40/40/40/20 = 280 epochs.
stages:
  - {name: residual_warmup, epochs: 60, train: [encoder, head], loss: {mse: 1.0}, horizon: 1,
     gate_fixed: true}                            # gate and lambda held at 1
  - {name: gated_fusion, epochs: 80, train: [encoder, head, gate], loss: {mse: 1.0}, horizon: 1}
  - {name: dynamic_consistency, epochs: 40, train: [mean], loss: {mse: 1.0, deriv: 0.1},
     horizon: 3}                                  # derivative of [x_k, x^_k+1..k+3]
  - {name: short_rollout, epochs: 40, train: [mean], loss: {rollout: 1.0}, horizon: 8}
  - {name: uncertainty_head, epochs: 40, train: [variance], loss: {nll: 1.0}, horizon: 1}
  - {name: joint_finetune, epochs: 20, train: [all], loss: {nll: 1.0, rollout: 1.0},
     horizon: 8, lr_scale: 0.1}
