# Flights converted from PX4 logs by `python -m ustar.data.px4 input=LOGS root=DIR`.
#  train: python train.py experiment=E5 data=px4 data.root=DIR [init_from=A_C172X_RUN]
#         trains on a deterministic episode-level split of the folder (docs/own-data.md):
#         the split's manifest goes to DIR/splits/<seed and fractions>/, the run's
#         config.yaml names it as data.root (data.source: DIR), and the normalisation is
#         fitted on its train episodes.
#  eval:  python eval.py run=RUN_DIR data=px4 data.root=DIR evaluates a frozen model on all
#         of DIR's episodes as they are; normalisation always comes from the model's
#         checkpoint, never from these data (SPEC §5).
_target_: ustar.data.own.SplitDataModule
root: ???          # the converter's output folder
subsets: [px4]     # its subsets (conf/px4.yaml: subset): split to train; evaluated by eval.py
make: python -m ustar.data.px4 input=LOGS root=${.root}   # how it is made (hint for a missing root)
source: null       # set by train.py to the folder split; data.root then names the split's folder
split:             # episode fractions per role (val/test: round(f * n), at least 1), and the
  train: 0.7       #   seed of the permutation that deals whole episodes to them
  val: 0.15
  test: 0.15
  seed: 0
split_root: null   # where the split's manifest is written (null: DIR/splits/seed<S>-train<f>-val<f>-test<f>)
dt: 0.02           # [s] the model's time step: 1 / conf/px4.yaml rate_hz; every episode is checked against it
history: 50        # H = 1.0 s of history (SPEC §2)
batch_size: 256
num_workers: 0     # 0 is safest on 2 cores and under joblib sweeps (Hydra #964)
on_device: auto    # keep the windows on the training device, batches gathered there (auto: on a GPU, without workers)
train_stride: ${budget.train_stride}
eval_stride: ${budget.eval_stride}
verify: true       # compare every file's SHA-256 with the manifest on load
inputs:            # what the network reads (ustar/data/inputs.py, docs/data.md "Input modes")
  states: clean    # clean | observed (a PX4 conversion's obs_* columns are its estimates)
  wind: true       # true (the log's wind estimate) | withheld (no wind channels)
