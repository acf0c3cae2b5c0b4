# Seconds: one epoch per stage, a few batches. For tests and wiring checks only.
epoch_scale: 0.001
train_stride: 20
eval_stride: 20
limit_train_batches: 2
limit_val_batches: 2
