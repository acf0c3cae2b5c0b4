# logger=mlflow: MLflow (pip install 'ustar[mlflow]'); runs go to ${paths.log_dir}/mlruns
# (`mlflow ui --backend-store-uri outputs/mlruns`) unless MLFLOW_TRACKING_URI names a server
mlflow:
  _target_: lightning.pytorch.loggers.MLFlowLogger
  experiment_name: ustar
  run_name: ${name}_seed${seed}
  save_dir: ${paths.log_dir}/mlruns
  log_model: false          # checkpoints stay in RUN_DIR/checkpoints/
