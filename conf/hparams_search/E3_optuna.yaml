# @package _global_
# A small Optuna search over E3's encoder size and learning rate (docs/training.md):
#   pip install 'ustar[optuna]'
#   python train.py -m hparams_search=E3_optuna budget=quick torch_threads=1
# Each trial is one training run below the multirun folder; the sweeper minimises
# optimized_metric (the validation one-step RMSE, never a test score) and writes the best
# parameters to optimization_results.yaml in the multirun folder.
defaults:
  - override /experiment: E3
  - override /hydra/sweeper: optuna

optimized_metric: val/one_step_rmse

hydra:
  sweeper:
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 1234           # the same trials for the same seed
      n_startup_trials: 4  # random trials before TPE models the objective
    direction: minimize
    study_name: E3_encoder_lr
    storage: null          # in memory; sqlite:///FILE keeps the study across runs
    n_trials: 12
    n_jobs: 1              # trials one after another (2 shared cores)
    params:
      model.net.encoder.hidden: choice(32, 64, 128, 256)
      model.optimizer.lr: tag(log, interval(0.0003, 0.003))
