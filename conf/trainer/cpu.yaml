# trainer=cpu: the default Trainer on the CPU (threads: torch_threads)
defaults:
  - default
  - _self_
accelerator: cpu
