# Benchmark protocol 2, "curated" (docs/leaderboard.md, "Earlier protocols"), kept for the records that name it
# (results/protocol_2/): the splits of protocol 3 (curated_train.yaml) but an uncurated train split.
name: curated
train_split: train          # uncurated: a curated train scene costs about 9 drawn candidates (docs/world.md)
val_split: val_curated
test_split: test_curated
profile: default            # 8 x 8 BEV tokens, a 32 x 32 planning BEV
train_samples: 10000        # one epoch over the first 10 000 train scenes, for every learned entry and batch
val_scenes: 512             # the fixed validation subset: the first 512 val_curated scenes
evaluations: 5              # validations per run, evenly spaced; the best and the last checkpoints are tested
warmup_fraction: 0.03       # linear warm-up over 3 % of the steps (3 of 100 epochs: DiffusionDrive, WoTE, MAP-World) ...
lr_schedule: cosine         # ... then cosine to 0 at the end of the budget
cache: [train]              # training reads a feature cache built once per data configuration
cache_root: results/cache
# The lr of each family, chosen by configs/sweeps/lr.yaml on validation (docs/leaderboard.md, "Learning rates");
# a learned entry whose class is not listed is refused until its family is swept.
lr:
  EgoStatusMLP: 3.0e-4      # swept: 1e-4 0.582, 3e-4 0.599, 1e-3 0.411 (val PDMS, 512 val_curated scenes)
  TransFuser: 1.1e-4        # swept: 3.5e-5 0.600, 1.1e-4 0.733, 3.5e-4 0.569 (falling: 0.569 -> 0.521)
  LatentTransFuser: 1.1e-4  # TransFuser's (the same backbone and optimiser)
