# trainer=ddp: Lightning's DDP over `devices` processes (NCCL on GPUs, gloo on the CPU),
# spawned from this process so that it works under Hydra multirun and in tests.
# Each process trains on its contiguous share of every single-process batch
# (ustar.data.datamodule.ShardedBatchSampler): data.batch_size stays the global batch, and a
# run equals the single-process one within float tolerance (tests/test_train.py).
# Unused parameters are allowed: the stage schedule freezes groups between stages.
# One GPU node: python train.py experiment=E5 trainer=ddp trainer.devices=4
# CPU (e.g. a test): trainer=ddp trainer.accelerator=cpu trainer.devices=2 torch_threads=1
defaults:
  - default
  - _self_
accelerator: auto
devices: 2
strategy: ddp_spawn_find_unused_parameters_true
use_distributed_sampler: false   # the data module shards the batches itself (see above)
