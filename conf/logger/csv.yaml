# logger=csv: RUN_DIR/csv/metrics.csv and hparams.yaml (no extra package)
csv:
  _target_: ustar.callbacks.csv_logger.ResumableCSVLogger  # a resumed run continues its file
  save_dir: ${paths.output_dir}
  name: csv
  version: ""               # no version_N subfolder
