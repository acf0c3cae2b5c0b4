# @package model.net.encoder
# The GRU of gru.yaml, driven statefully in rollouts: the history is encoded once and the
# hidden state advances one GRU step per predicted sample, every sample in the frame of the
# rollout's start sample (docs/training.md "Stateful encoder"). One-step prediction is the
# same GRU pass as gru.yaml's; only rollouts differ.
defaults:
  - gru
  - _self_
stateful: true
