# NAVSIM's TransFuser recipe (navsim/planning/script/config: default_training.yaml, transfuser_agent.yaml)
# on the `paper` profile: camera 1024 x 256, LiDAR 256 x 256, BEV 128 x 256, two ResNet-34s (65 tokens),
# Adam lr 1e-4 without a scheduler, batch 64, 100 epochs, 16-bit mixed precision, DDP over every GPU.
#   mapworld fit --config zoo/transfuser.yaml --config configs/recipes/navsim_gpu.yaml
# The model's profile follows the data's. The same overlay serves zoo/ltf.yaml. ImageNet weights for the image branch: image_weights: <file>.
# zoo: zoo/transfuser.yaml
model:
  init_args:
    image_backbone: resnet34
    lidar_backbone: resnet34
    lr: 1.0e-4
data:
  init_args:
    batch_size: 64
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
