# The --quick look at a protocol-3 leaderboard: its splits and profile on a tiny budget. Not a result.
name: curated-train-quick
train_split: train_curated
val_split: val_curated
test_split: test_curated
profile: default
train_samples: 320
val_scenes: 16
evaluations: 2
warmup_fraction: 0.03
lr_schedule: cosine
test_scenes: 200
cache: []
