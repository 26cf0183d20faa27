# MAP-World's recipe (../shared/paper/map_world.tex, "Implementation Details") on the `paper` profile:
# camera 1024 x 256, LiDAR 256 x 256 (64 m x 64 m), two ResNet-34s, AdamW lr 6e-4 as in the zoo entry (weight decay 1e-4 and
# the cosine schedule are DiffusionDrive's, whose settings the paper's ablations use), total batch 256
# (2 x A100-80GB: 128 per GPU), 100 epochs, 16-bit mixed precision, DDP over every GPU.
#   mapworld fit --config zoo/map_world.yaml --config configs/recipes/map_world_gpu.yaml
# The model's profile follows the data's. The same overlay serves zoo/map_only.yaml and every ablation
# (add it last: --config zoo/map_world.yaml --config configs/ablations/X.yaml --config configs/recipes/map_world_gpu.yaml).
# On fewer GPUs set data.init_args.batch_size so that GPUs x batch_size = 256 (or scale the lr).
# zoo: zoo/map_world.yaml
model:
  init_args:
    image_backbone: resnet34
    lidar_backbone: resnet34
    warmup_steps: 500
data:
  init_args:
    batch_size: 128
    num_workers: 8
    source:
      init_args:
        profile: paper
trainer:
  accelerator: auto
  devices: auto
  strategy: auto
  precision: 16-mixed
  max_epochs: 100
  limit_train_batches: null
  val_check_interval: null
  limit_val_batches: null
