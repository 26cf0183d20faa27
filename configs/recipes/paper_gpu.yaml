# Each planner's published recipe (mapworld/models/recipes.py: optimiser, lr, schedule, epochs, ResNet-34s,
# the per-GPU batch from the published batch and the device count) on the embedded world's `paper` profile
# (camera 1024 x 256, LiDAR 256 x 256, BEV 128 x 256), 16-bit mixed precision, DDP over every GPU:
#   mapworld fit --config zoo/map_world.yaml --config configs/recipes/paper_gpu.yaml
# It layers over every trainable zoo entry and ablation (add it last); on NAVSIM data use configs/navsim.yaml.
# zoo: zoo/map_world.yaml
recipe: published
data:
  init_args:
    num_workers: 8
    source:
      init_args:
        profile: paper
trainer:
  accelerator: auto
  devices: auto
  strategy: auto
  precision: 16-mixed
  limit_train_batches: null
  val_check_interval: null
  limit_val_batches: null
