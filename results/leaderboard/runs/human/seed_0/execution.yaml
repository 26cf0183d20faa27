# written by mapworld leaderboard (configs/leaderboard.yaml, protocol configs/protocols/curated_train.yaml): the evaluation caches of this run; not part of its config hash
data:
  init_args:
    source:
      init_args:
        cache:
          test: results/cache/test-663dcf90404e1aaa
          test_curated: results/cache/test_curated-ff044b24e5c9e455
          val_curated: results/cache/val_curated-021bc44aadafc02a
