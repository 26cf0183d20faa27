# DiffusionDrive (Liao et al., CVPR 2025; docs/models.md): TransFuser perception, truncated diffusion over
# 20 k-means trajectory anchors, a 2-layer cascade decoder, 2 denoising steps at inference.
# First cluster the anchors of the training split this config trains on:
#   mapworld anchors --k 20 --dims xy --data zoo/diffusiondrive.yaml
#   mapworld fit --config zoo/diffusiondrive.yaml
# This is the CPU schedule on the embedded world's `default` profile (docs/models.md: the measured time);
# the public recipe is AdamW 6e-4 (wd 1e-4), 3 warm-up epochs then cosine, 100 epochs, batch 64 x 8 GPUs.
seed_everything: 0
model:
  class_path: mapworld.models.diffusiondrive.DiffusionDrive
  init_args:
    profile: null  # follows the data source
    image_backbone: resnet18
    lidar_backbone: resnet18
    image_weights: false
    num_modes: 20
    anchors: null  # the file `mapworld anchors --k 20 --dims xy` wrote for this data's training split
    diffusion_layers: 2
    truncation_step: 8
    denoising_steps: 2
    lr: 6.0e-4
    weight_decay: 1.0e-4
    lr_schedule: cosine
    warmup_steps: 50
data:
  class_path: mapworld.data.datamodule.DrivingDataModule
  init_args:
    batch_size: 8
    num_workers: 2
    source:
      class_path: mapworld.data.datamodule.WorldSource
      init_args:
        profile: default
        sensors: true
trainer:
  accelerator: cpu
  max_epochs: 1
  limit_train_batches: 720  # 5 760 samples of the shuffled train split (docs/models.md: the measured time)
  val_check_interval: 0.5
  limit_val_batches: 8  # validation during training on a fixed subset of val (64 scenes); test uses the whole split
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs
      name: diffusiondrive
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/pdms
        mode: max
        save_last: true
