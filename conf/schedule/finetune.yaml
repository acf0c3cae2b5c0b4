# E8 (SPEC §3): E7's converged checkpoint + 10 epochs of 250-step (5 s) rollout fine-tuning;
# E9 applies the same stage to E5 (issue #15).
stages:
  - {name: rollout250, epochs: 10, train: [all], loss: {rollout: 1.0}, horizon: 250,
     lr_scale: 0.3}
