# A first look in minutes: the same stages, 1/10 of each stage's epochs (at least 1),
# every 8th training window. Same protocol, scaled down; not the paper's numbers.
epoch_scale: 0.1
train_stride: 8
eval_stride: 2
limit_train_batches: 1.0
limit_val_batches: 1.0
