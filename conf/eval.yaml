# python eval.py run=RUN_DIR                 evaluate one trained run (writes RUN_DIR/eval/)
# python eval.py run=RUN_DIR subset=ood_wind only some subsets (writes RUN_DIR/eval/subset=.../)
# python eval.py run=RUN_DIR data=px4 data.root=OUT   real flights converted by ustar.data.px4
# python eval.py aggregate=MULTIRUN_DIR      five-seed tables and figures of all runs below
# python eval.py ensemble=SWEEP_DIR          the seed runs of one variant as an ensemble (SWEEP_DIR/ensemble/)
defaults:
  - _self_
  - paths: default
  - evaluation: default
  - data: null     # data=px4: converted real flights (conf/data/px4.yaml)
  - override hydra/job_logging: default

run: null          # a training run folder (config.yaml + checkpoints/)
aggregate: null    # a folder holding evaluated runs (a multirun folder)
ensemble: null     # a sweep folder of one variant's seed runs: rollout uncertainty of their deep ensemble
subset: null       # a subset name or a list; null: evaluation.subsets
checkpoint: last   # last: the final model; best: the best one-step epoch (into .../checkpoint=best/)
progress: true     # run=: a progress bar on stderr over the evaluation's phases (subsets x one-step, rollouts, multi-start, sampled)
torch_threads: null  # CPU threads (null: OMP_NUM_THREADS, else 1 under hydra/launcher=joblib, else physical cores)
allow_targets: []  # your own classes a checkpoint may name, e.g. [mypkg.MyEncoder] (docs/reliability.md)

hydra:
  run:
    dir: ${paths.log_dir}/eval_logs/${now:%Y-%m-%d_%H-%M-%S_%f}
  sweep:
    dir: ${paths.log_dir}/eval_logs/multirun/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra:job.override_dirname}
