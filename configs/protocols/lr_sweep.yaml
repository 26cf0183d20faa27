# The learning-rate sweep of protocol 3 (configs/sweeps/lr.yaml): its splits, profile, warm-up and schedule on
# a quarter of its budget (one epoch over the first 2 500 train_curated scenes), scored on the validation subset
# itself. Never on test. Protocol 2's sweep (train uncurated) is archived in results/protocol_2/lr_sweep.
name: curated-train-lr-sweep
train_split: train_curated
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
