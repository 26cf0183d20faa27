# WoTE (Li et al., ICCV 2025; docs/models.md): TransFuser backbone, k-means (x, y, heading) anchors with
# offset refinement, a BEV world model per anchor, imitation + simulation reward heads, selection by the
# weighted log-score. First cluster the anchors and score them on the training split this config trains on:
#   mapworld anchors --k 64 --dims xyh --data zoo/wote.yaml
#   mapworld anchor-scores --k 64 --data zoo/wote.yaml
#   mapworld fit --config zoo/wote.yaml
# This is the CPU schedule on the embedded world's `default` profile with 64 anchors (WoTE: 256; docs/models.md
# says what each costs) and one epoch over the first 5 760 training samples, which the score file covers.
# The public recipe is AdamW 1e-4 (wd 1e-4), 3 warm-up epochs then cosine to 100 epochs, stopped at 30,
# batch 16 x 8 GPUs.
seed_everything: 0
model:
  class_path: mapworld.models.wote.WoTE
  init_args:
    profile: null  # follows the data source
    image_backbone: resnet18
    lidar_backbone: resnet18
    image_weights: false
    num_anchors: 64
    anchors: null  # the file `mapworld anchors --k 64 --dims xyh` wrote for this data's training split
    sim_rewards: null  # the file `mapworld anchor-scores --k 64` wrote for those anchors
    lr: 1.0e-4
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
        world:
          train_size: 5760  # the first 5 760 samples of the default train split: one epoch of 720 batches
trainer:
  accelerator: cpu
  max_epochs: 1
  limit_train_batches: 720
  val_check_interval: 0.5
  limit_val_batches: 8  # validation during training on a fixed subset of val (64 scenes); test uses the whole split
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs
      name: wote
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/pdms
        mode: max
        save_last: true
