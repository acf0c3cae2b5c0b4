# The one LightningModule and the one predictor; the blocks below are chosen per experiment.
defaults:
  - physics: null
  - encoder: null
  - gate: null
  - uncertainty: null
  - _self_

_target_: ustar.lit.dynamics.DynamicsModule
net:
  _target_: ustar.models.predictor.NextStatePredictor
  dt: ${data.dt}
  head: {hidden: 128, layers: 1}
  lambda_init: 1.0     # global physics coefficient of gated models (SPEC §3: initialised at 1)
  attitude_scheme: euler  # kinematic_step: euler matches JSBSim's attitude ~200x closer than heun
  inputs: {states: "${data.inputs.states}", wind: "${data.inputs.wind}"}  # fix the input width (ustar/data/inputs.py)
  history_frame: null  # current|increment|start; null: increment if the encoder is stateful, else current (docs/training.md)
prior_penalty: 0.0  # weight of the pull of the hybrid's derivative toward the prior's (residual variants; docs/training.md)
optimizer:
  _target_: torch.optim.AdamW
  lr: 1.0e-3
  weight_decay: 1.0e-4
