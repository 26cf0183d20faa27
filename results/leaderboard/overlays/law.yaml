# written by mapworld leaderboard (configs/leaderboard.yaml, protocol configs/protocols/curated_train.yaml): do not edit
data:
  class_path: mapworld.data.datamodule.DrivingDataModule
  init_args:
    source:
      class_path: mapworld.data.datamodule.WorldSource
      init_args:
        cache:
          train_curated: results/cache/train_curated-f61bbdbec7d8e45b
        profile: default
        world:
          train_curated_size: 5000
          val_curated_size: 512
    test_split: test_curated
    train_split: train_curated
    val_split: val_curated
model:
  init_args:
    lr_schedule: cosine
    schedule_epochs: null
    warmup_epochs: 0.06
    warmup_steps: 0
trainer:
  check_val_every_n_epoch: 1
  limit_train_batches: null
  limit_val_batches: null
  max_epochs: 2
  max_steps: -1
  val_check_interval: 0.3333333333333333
