# The full protocol: every stage's epochs as configured, every training window.
epoch_scale: 1.0
train_stride: 1
eval_stride: 1
limit_train_batches: 1.0
limit_val_batches: 1.0
