# NAVSIM (real data, docs/navsim.md) with each planner's published recipe, layered over any zoo entry:
#   export OPENSCENE_DATA_ROOT=... NUPLAN_MAPS_ROOT=... NAVSIM_DEVKIT_ROOT=<navsim clone, for the token lists>
#   mapworld fit --config zoo/map_world.yaml --config configs/navsim.yaml
# Trains on navtrain (logs trainval), validates and tests on navtest (logs test) at the `paper` profile
# (camera 1024 x 256, LiDAR 256 x 256, BEV 128 x 256), 16-bit mixed precision, DDP over every GPU.
# `recipe: published` applies the model's paper recipe (mapworld/models/recipes.py): optimiser, lr,
# schedule, epochs (100; WoTE 30), ResNet-34 backbones, and the per-GPU batch from the published global
# batch and the device count (MAP-World: 256 in total; TransFuser, DiffusionDrive: 64 per GPU).
# A feature cache speeds training up: mapworld data cache --config configs/navsim.yaml --split navtrain --to DIR,
# then --data.init_args.source.init_args.cache='{navtrain: DIR}'.
recipe: published
data:
  class_path: mapworld.data.datamodule.DrivingDataModule
  init_args:
    num_workers: 8
    train_split: navtrain
    val_split: navtest
    test_split: navtest
    source:
      class_path: mapworld.data.navsim.source.NavsimSource
      init_args:
        profile: paper
        sensors: true
        frame_interval: 1  # navtrain / navtest windows overlap (scene_filter/navtrain.yaml)
        splits:
          navtrain: {logs: trainval, tokens: navtrain}
          navtest: {logs: test, tokens: navtest}
          private_test_e2e: {logs: private_test_e2e, tokens: private_test_e2e, annotated: false}
trainer:
  accelerator: auto
  devices: auto
  strategy: auto
  precision: 16-mixed
  limit_train_batches: null
  val_check_interval: null
  limit_val_batches: null
