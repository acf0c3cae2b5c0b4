# logger=tensorboard (default): RUN_DIR/tensorboard/ (`tensorboard --logdir outputs`; HPARAMS
# compares runs by their hyperparameters and the headline metrics, train.yaml: hparams_metrics)
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}
  name: tensorboard
  version: ""               # no version_N subfolder: one run folder, one log
  default_hp_metric: false  # the HPARAMS metrics are logged at the end of the run
