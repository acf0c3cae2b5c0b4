# trainer=gpu: the default Trainer on one CUDA GPU (refused before any work where torch sees
# none). Not yet measured on a GPU in this project (docs/training.md "How long it takes").
defaults:
  - default
  - _self_
accelerator: gpu
devices: 1
