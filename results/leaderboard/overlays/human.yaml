# written by mapworld leaderboard (configs/leaderboard.yaml, protocol configs/protocols/curated_train.yaml): do not edit
data:
  class_path: mapworld.data.datamodule.DrivingDataModule
  init_args:
    source:
      class_path: mapworld.data.datamodule.WorldSource
      init_args:
        profile: default
        world:
          train_curated_size: 5000
          val_curated_size: 512
    test_split: test_curated
    train_split: train_curated
    val_split: val_curated
trainer:
  check_val_every_n_epoch: 1
  limit_train_batches: null
  limit_val_batches: null
  max_epochs: 2
  max_steps: -1
  val_check_interval: 0.3333333333333333
