_target_: lightning.Trainer
accelerator: auto
devices: 1
max_steps: -1                   # a step budget (tests use it to cut a run short)
gradient_clip_val: 1.0          # rollout training back-propagates through many steps
deterministic: true             # same seed, same metrics on CPU
log_every_n_steps: 10
check_val_every_n_epoch: 1       # validate every N epochs (docs/training.md: N > 1 saves most of the validation pass's ~14 %)
limit_train_batches: ${budget.limit_train_batches}
limit_val_batches: ${budget.limit_val_batches}
num_sanity_val_steps: 1
enable_progress_bar: true
