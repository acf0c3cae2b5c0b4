# python eval.py run=RUN_DIR                 evaluate one trained run (writes RUN_DIR/eval/)
# python eval.py run=RUN_DIR subset=ood_wind only some subsets (writes RUN_DIR/eval/subset=.../)
# python eval.py run=RUN_DIR data=px4 data.root=OUT   real flights converted by ustar.data.px4
# python eval.py aggregate=MULTIRUN_DIR      five-seed tables and figures of all runs below
defaults:
  - _self_
  - paths: default
  - evaluation: default
  - data: null     # data=px4: converted real flights (conf/data/px4.yaml)
  - override hydra/job_logging: default

run: null          # a training run folder (config.yaml + checkpoints/)
aggregate: null    # a folder holding evaluated runs (a multirun folder)
subset: null       # a subset name or a list; null: evaluation.subsets

hydra:
  run:
    dir: ${paths.log_dir}/eval_logs/${now:%Y-%m-%d_%H-%M-%S_%f}
  sweep:
    dir: ${paths.log_dir}/eval_logs/multirun/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra:job.override_dirname}
