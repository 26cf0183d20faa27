# written by mapworld leaderboard (configs/sweeps/lr.yaml, protocol configs/protocols/lr_sweep.yaml): the evaluation caches of this run; not part of its config hash
data:
  init_args:
    source:
      init_args:
        cache:
          train_curated: results/cache/train_curated-ec7eb398aa02a33f
          val_curated: results/cache/val_curated-021bc44aadafc02a
