# The learning-rate sweep of protocol 2 (configs/sweeps/lr.yaml): its splits, profile, warm-up and schedule
# on a quarter of its budget, scored on the validation subset itself. Never on test.
name: curated-lr-sweep
train_split: train
val_split: val_curated
test_split: val_curated
profile: default
train_samples: 2500
val_scenes: 512
evaluations: 2
warmup_fraction: 0.03
lr_schedule: cosine
cache: [train]
cache_root: results/cache
