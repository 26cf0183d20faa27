# The embedded driving world: the default data source of every zoo config (docs/world.md).
# zoo: zoo/ego_mlp.yaml
# Layer it after a zoo config: --config zoo/<planner>.yaml --config configs/data/world.yaml
data:
  class_path: mapworld.data.datamodule.DrivingDataModule
  init_args:
    batch_size: 16
    num_workers: 2
    seed: 0
    source:
      class_path: mapworld.data.datamodule.WorldSource
      init_args:
        profile: default
        world:
          seed: 0
          train_size: 20000
          val_size: 2000
          test_size: 2000
          ood_size: 2000
          k_gt: 6
          future_bev_horizons: [2.0, 4.0]
