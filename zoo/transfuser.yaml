# TransFuser as NAVSIM builds it (camera + LiDAR, GPT fusion at 4 scales, 1 trajectory + 30 agent
# queries, BEV semantics); mapworld fit --config zoo/transfuser.yaml
# This is the CPU schedule on the embedded world's `default` profile (docs/models.md: about 15 minutes
# on 2 cores). NAVSIM's GPU recipe (paper profile, ResNet-34s, batch 64, 100 epochs, 16-mixed):
#   --config zoo/transfuser.yaml --config configs/recipes/paper_gpu.yaml   (on NAVSIM data: configs/navsim.yaml)
seed_everything: 0
model:
  class_path: mapworld.models.transfuser.TransFuser
  init_args:
    profile: null  # follows the data source
    image_backbone: resnet18
    lidar_backbone: resnet18
    image_weights: false
    lr: 3.0e-4  # NAVSIM: 1e-4 constant at batch 64 for 100 epochs; the short CPU schedule learns faster at 3e-4, batch 8
    lr_schedule: cosine  # ... and ends on a decayed lr instead of NAVSIM's constant one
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
  limit_train_batches: 960  # 7 680 samples of the shuffled train split (docs/models.md: the measured time)
  val_check_interval: 0.5  # every 480 batches
  limit_val_batches: 8  # validation during training on a fixed subset of val (64 scenes); test uses the whole split
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs
      name: transfuser
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/pdms
        mode: max
        save_last: true
