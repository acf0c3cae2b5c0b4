# python -m ustar.data.generate [root=DIR] [seed=S] [workers=N] [any key of conf/generator/c172x.yaml]
# The dataset definition sits at the top level, so `episode_s=4` or `subsets.test.count=2` work.
defaults:
  - generator@_global_: c172x
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

root: ${oc.env:USTAR_DATA,outputs/data}/c172x_seed${seed}   # dataset folder
workers: null        # processes; null = all cores. Output bytes do not depend on it
progress: true       # progress bar on stderr

hydra:
  output_subdir: null   # generation writes only the dataset folder
  run:
    dir: .
