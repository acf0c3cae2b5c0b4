# Where things go. Relative paths are relative to the directory train.py is started from.
log_dir: outputs
data_dir: ${oc.env:USTAR_DATA,outputs/data}
output_dir: ${hydra:runtime.output_dir}   # tests override this (the compose API has no HydraConfig)
