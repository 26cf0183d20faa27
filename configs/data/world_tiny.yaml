# A small embedded world for smoke tests: tiny sensor profile, small splits.
# zoo: zoo/ego_mlp.yaml
data:
  class_path: mapworld.data.datamodule.DrivingDataModule
  init_args:
    batch_size: 4
    num_workers: 0
    source:
      class_path: mapworld.data.datamodule.WorldSource
      init_args:
        profile: tiny
        world:
          train_size: 64  # at least the 64 anchors WoTE's zoo entry clusters
          val_size: 8
          test_size: 8
          ood_size: 8
