# No training (E1: the physics prior is evaluated as is).
stages: []
