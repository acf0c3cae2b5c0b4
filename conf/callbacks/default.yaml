checkpoint:                       # the best epoch by validation one-step RMSE (what is tested)
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  monitor: val/one_step_rmse      # val/loss changes meaning between stages
  mode: min
  save_top_k: 1
  filename: best
  auto_insert_metric_name: false
  enable_version_counter: false
last_checkpoint:                  # every epoch, for resume (save_last only follows top-k saves)
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  monitor: null
  save_top_k: 1
  every_n_epochs: 1
  save_on_train_epoch_end: true   # every epoch also under trainer.check_val_every_n_epoch > 1
  filename: last
  enable_version_counter: false
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
