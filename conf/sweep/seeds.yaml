# @package _global_
# python train.py experiment=E5 sweep=seeds   (five training seeds of SPEC §4)
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      seed: 42,142,242,342,442
