# E9 ablation (issue #15): the rollout fine-tune as a horizon curriculum, 50 then 250 steps
# (1 s, then 5 s), the same 10 epochs and learning rate as `finetune`. E5's own stages
# supply the 8-step start of the curriculum (8 -> 50 -> 250).
# python train.py experiment=E9 schedule=finetune_curriculum init_from=<E5 run or sweep>
stages:
  - {name: rollout50, epochs: 5, train: [all], loss: {rollout: 1.0}, horizon: 50,
     lr_scale: 0.3}
  - {name: rollout250, epochs: 5, train: [all], loss: {rollout: 1.0}, horizon: 250,
     lr_scale: 0.3}
