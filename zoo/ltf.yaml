# NAVSIM's latent TransFuser (camera only; a learned tensor replaces the LiDAR; GPT fusion at 4 scales, 1 trajectory + 30 agent
# queries, BEV semantics); mapworld fit --config zoo/ltf.yaml
# This is the CPU schedule on the embedded world's `default` profile (docs/models.md: about 15 minutes
# on 2 cores). NAVSIM's GPU recipe (paper profile, ResNet-34s, batch 64, 100 epochs, 16-mixed):
#   --config zoo/ltf.yaml --config configs/recipes/paper_gpu.yaml
seed_everything: 0
model:
  class_path: mapworld.models.transfuser.LatentTransFuser
  init_args:
    profile: null  # follows the data source
    image_backbone: resnet18
    lidar_backbone: resnet18
    image_weights: false
    lr: 3.0e-4  # NAVSIM: 1e-4 at batch 64 for 100 epochs; the short CPU schedule learns faster at 3e-4, batch 8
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
  limit_train_batches: 1152  # 9 216 samples of the shuffled train split (measured: 16.6 min on 2 cores, docs/models.md)
  val_check_interval: 0.3334  # every 384 batches
  limit_val_batches: 8  # validation during training on a fixed subset of val (64 scenes); test uses the whole split
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs
      name: ltf
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/pdms
        mode: max
        save_last: true
