# python train.py experiment=E5   (see README). Order: _self_ first, experiment after the
# base groups, so an experiment's values win (STYLE §2).
defaults:
  - _self_
  - paths: default
  - data: jsbsim_c172
  - model: predictor
  - schedule: two_stage
  - trainer: default
  - callbacks: default
  - logger: tensorboard   # logger=csv|wandb|mlflow (conf/logger/)
  - budget: full
  - evaluation: default
  - experiment: null
  - fidelity: null        # fidelity=moderate|coarse: a degraded physics prior (conf/fidelity/)
  - sweep: null
  - hparams_search: null  # hparams_search=E3_optuna -m: an Optuna search (docs/training.md)
  - override hydra/job_logging: default

name: default          # set by each experiment; names the run folder
seed: 42               # seeds data order, initialisation and workers (SPEC §4: 42 142 242 342 442)
train: true            # E1 (physics only) sets false: evaluated as is
eval: true             # run the full evaluation (eval.py) at the end
compile: false         # torch.compile the physics prior's derivative in training (pays for budget=full; docs/training.md)
lean_step: auto        # true: no device-to-host read in a training step (the non-finite check and the progress bar read every trainer.log_every_n_steps); auto: on a GPU (docs/training.md)
torch_threads: null    # CPU threads per job (null: OMP_NUM_THREADS, else 1 under hydra/launcher=joblib, else physical cores)
ckpt_path: null        # resume: a checkpoint file, or a run folder (its checkpoints/last.ckpt)
allow_targets: []      # your own classes the config may build, e.g. [mypkg.MyEncoder] (docs/api.md)
init_from: null        # start from another run's weights (E8: an E7 run folder, checkpoint, or E7 sweep folder)
init_required: null    # set by experiments that must start from another (E8: E7)
schedule:
  sequence: 1          # one-step stages of a stateful encoder train on sequences of this many targets (docs/training.md)
  rollout_starts: 1    # rollout stages of a stateful encoder begin this many rollouts along each window's sequence (docs/training.md)
optimized_metric: val/one_step_rmse  # what train.py returns to a sweeper (Optuna): a val/ key of metrics.json, never test/
# what the loggers record at the end as the run's hyperparameters (TensorBoard's HPARAMS
# view) and the headline results next to them (keys of metrics.json; absent ones skipped)
hparams_keys: [name, seed, model.net, model.optimizer, schedule.stages, schedule.sequence, schedule.rollout_starts, budget, data.history, data.batch_size]
hparams_metrics: [val/one_step_rmse, test/one_step_rmse, test/rollout_rmse@5s, test/rollout_pos_rmse_m, test/picp95, test/nll]

hydra:
  run:
    dir: ${paths.log_dir}/runs/${name}/${now:%Y-%m-%d_%H-%M-%S_%f}
  sweep:
    dir: ${paths.log_dir}/multirun/${now:%Y-%m-%d_%H-%M-%S_%f}
    # experiment stays in the subdir: experiment=E1,E2 with equal seeds must not collide
    subdir: ${hydra:job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [sweep, hydra/launcher, data.root, paths.log_dir, init_from, ckpt_path]  # paths: no nested folders
