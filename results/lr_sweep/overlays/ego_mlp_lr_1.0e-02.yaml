# written by mapworld leaderboard (configs/sweeps/lr.yaml, protocol configs/protocols/lr_sweep.yaml): do not edit
data:
  class_path: mapworld.data.datamodule.DrivingDataModule
  init_args:
    source:
      class_path: mapworld.data.datamodule.WorldSource
      init_args:
        cache:
          train_curated: results/cache/train_curated-ec7eb398aa02a33f
        profile: default
        world:
          train_curated_size: 2500
          val_curated_size: 512
    test_split: val_curated
    train_split: train_curated
    val_split: val_curated
model:
  init_args:
    lr: 0.01
    lr_schedule: cosine
    schedule_epochs: null
    warmup_epochs: 0.03
    warmup_steps: 0
trainer:
  check_val_every_n_epoch: 1
  limit_train_batches: null
  limit_val_batches: null
  max_epochs: 1
  max_steps: -1
  val_check_interval: 0.5
