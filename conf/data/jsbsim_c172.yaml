# The generated JSBSim c172x dataset (SPEC §1, §2); generated on first use if missing.
defaults:
  - /generator@generator: c172x
  - inputs/wind_estimate@inputs.wind_estimate
  - _self_

_target_: ustar.data.datamodule.FlightDataModule
root: ${paths.data_dir}/c172x_seed${.generator.seed}
dt: ${.generator.dt}
history: 50            # H = 1.0 s of history (SPEC §2)
batch_size: 256
num_workers: 0         # 0 is safest on 2 cores and under joblib sweeps (Hydra #964)
on_device: auto        # keep the windows on the training device, batches gathered there (auto: on a GPU, without workers)
train_stride: ${budget.train_stride}
eval_stride: ${budget.eval_stride}
generate_workers: null # processes for generation (null: all cores)
verify: true           # compare every file's SHA-256 with the manifest on load
inputs:                # what the network reads (ustar/data/inputs.py, docs/data.md "Input modes")
  states: clean        # clean | observed: the obs_* columns, dropouts held + a "held" flag channel
  wind: true           # true | estimated (inputs.wind_estimate) | withheld (no wind channels, still-air prior)
