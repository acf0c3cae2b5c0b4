# @package model.net.encoder
# The GRU of gru.yaml, driven statefully in rollouts: the history is encoded once and the
# hidden state advances one GRU step per predicted sample. Every sample enters against its
# predecessor (model.net.history_frame: null resolves to increment: heading and position as
# increments, wind in the sample's own heading frame), so no input leaves the range of a
# training window however long the rollout (docs/training.md "Stateful encoder").
# model.net.history_frame=start is the first version's frame (the rollout's start sample).
defaults:
  - gru
  - _self_
stateful: true
# Re-encode every R rollout steps: begin afresh on the rollout's trailing H samples (recorded
# and fed back), so the hidden state never runs more than H + R - 1 steps from zero; null:
# never (docs/training.md "Re-encoding a stateful rollout"). Training's 8-step rollouts see
# no change for R >= 8; an evaluation can try another R (evaluation.reencode_every).
reencode_every: null
