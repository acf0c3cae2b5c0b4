# logger=csv: RUN_DIR/csv/metrics.csv and hparams.yaml (no extra package)
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${paths.output_dir}
  name: csv
  version: ""               # no version_N subfolder
