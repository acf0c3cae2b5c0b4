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
  - budget: full
  - evaluation: default
  - experiment: null
  - sweep: null
  - override hydra/job_logging: default

name: default          # set by each experiment; names the run folder
seed: 42               # seeds data order, initialisation and workers (SPEC §4: 42 142 242 342 442)
train: true            # E1 (physics only) sets false: evaluated as is
eval: true             # run the full evaluation (eval.py) at the end
torch_threads: null    # CPU threads per job (null: torch's default); 1 under parallel local sweeps
ckpt_path: null        # resume: a checkpoint file, or a run folder (its checkpoints/last.ckpt)
init_from: null        # start from another run's weights (E8: an E7 run folder, checkpoint, or E7 sweep folder)
init_required: null    # set by experiments that must start from another (E8: E7)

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
        exclude_keys: [sweep, hydra/launcher, data.root, paths.log_dir]
