# logger=wandb: Weights & Biases (pip install 'ustar[wandb]'; `wandb login`, or
# WANDB_MODE=offline to log into RUN_DIR/wandb/ only)
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${paths.output_dir}
  project: ustar
  name: ${name}_seed${seed}
  log_model: false          # checkpoints stay in RUN_DIR/checkpoints/
