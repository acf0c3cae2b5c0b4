# The generated JSBSim c172x dataset (SPEC §1, §2); generated on first use if missing.
defaults:
  - /generator@generator: c172x
  - _self_

_target_: ustar.data.datamodule.FlightDataModule
root: ${paths.data_dir}/c172x_seed${.generator.seed}
dt: ${.generator.dt}
history: 50            # H = 1.0 s of history (SPEC §2)
batch_size: 256
num_workers: 0         # 0 is safest on 2 cores and under joblib sweeps (Hydra #964)
train_stride: ${budget.train_stride}
eval_stride: ${budget.eval_stride}
generate_workers: null # processes for generation (null: all cores)
verify: true           # compare every file's SHA-256 with the manifest on load
