# @package _global_
# python train.py sweep=variants   (E2-E7 x five seeds: the five-seed table; E8 needs E7 runs)
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      experiment: E2,E3,E4,E5,E6,E7
      seed: 42,142,242,342,442
