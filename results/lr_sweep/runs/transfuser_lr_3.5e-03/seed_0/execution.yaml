# written by mapworld leaderboard (configs/sweeps/lr.yaml, protocol configs/protocols/lr_sweep.yaml): the evaluation caches of this run; not part of its config hash
data:
  init_args:
    source:
      init_args:
        cache:
          train_curated: results/cache/train_curated-b171061fa9ba6e5e
          val_curated: results/cache/val_curated-e3fd42f36d0b69ca
