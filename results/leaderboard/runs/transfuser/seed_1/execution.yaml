# written by mapworld leaderboard (configs/leaderboard.yaml, protocol configs/protocols/curated_train.yaml): the evaluation caches of this run; not part of its config hash
data:
  init_args:
    source:
      init_args:
        cache:
          test: results/cache/test-c5d58d1c543ded41
          test_curated: results/cache/test_curated-a7cdc9a30b07d481
          train_curated: results/cache/train_curated-ebf39ea603592316
          val_curated: results/cache/val_curated-e3fd42f36d0b69ca
