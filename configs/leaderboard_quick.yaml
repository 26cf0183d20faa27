# The --quick profile of `mapworld leaderboard`, layered on every entry: 40 training batches from the first
# 320 training samples, one validation on 2 batches, 200 test scenes. A fast look, not a result.
# zoo: zoo/ego_mlp.yaml
data:
  class_path: mapworld.data.datamodule.DrivingDataModule
  init_args:
    source:
      class_path: mapworld.data.datamodule.WorldSource
      init_args:
        world:
          train_size: 320
          test_size: 200
trainer:
  max_epochs: 1
  limit_train_batches: 40
  val_check_interval: 1.0
  limit_val_batches: 2
