# Benchmark protocol 3, "curated-train" (docs/leaderboard.md, "The protocol"): what configs/leaderboard.yaml
# and configs/leaderboard_ablations.yaml put on every entry, last, through mapworld/protocol.py. Protocol 2
# (curated.yaml) trained on the uncurated train split; its runs are archived in results/protocol_2/.
name: curated-train
train_split: train_curated  # NAVSIM filters navtrain as it filters navtest; scenes from the shipped manifest
val_split: val_curated
test_split: test_curated
profile: default            # 8 x 8 BEV tokens, a 32 x 32 planning BEV
train_samples: 5000         # the first 5 000 train_curated scenes ...
epochs: 2                   # ... twice: 10 000 training samples for every learned entry and batch
val_scenes: 512             # the fixed validation subset: the first 512 val_curated scenes
evaluations: 6              # validations per run, 3 per epoch; the best and the last checkpoints are tested
warmup_fraction: 0.03       # linear warm-up over 3 % of the steps (3 of 100 epochs: DiffusionDrive, WoTE, MAP-World) ...
lr_schedule: cosine         # ... then cosine to 0 at the end of the budget
cache: [train]              # training reads a feature cache built once per data configuration
cache_root: results/cache
# The lr of each family (docs/leaderboard.md, "Learning rates"): protocol 3's sweep (results/lr_sweep; val PDMS
# on 512 val_curated scenes after 2 500 training samples). A learned entry whose class is not listed is refused
# until its family is swept (configs/sweeps/lr.yaml).
lr:
  EgoStatusMLP: 3.0e-3      # 1e-4 0.586, 3e-4 0.559, 1e-3 0.636, 3e-3 0.689, 1e-2 0.494
  TransFuser: 1.1e-3        # 3.5e-5 0.580, 1.1e-4 0.639, 3.5e-4 0.692, 1.1e-3 0.711, 3.5e-3 0.578
  LatentTransFuser: 1.1e-3  # TransFuser's (the same backbone and optimiser)
