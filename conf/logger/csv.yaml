# logger=csv: RUN_DIR/csv/metrics.csv and hparams.yaml (no extra package)
csv:
  _target_: ustar.callbacks.csv_logger.AppendingCSVLogger  # keeps rows already there
  save_dir: ${paths.output_dir}
  name: csv
  version: ""               # no version_N subfolder
