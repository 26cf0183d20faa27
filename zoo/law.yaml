# LAW (Li et al., ICLR 2025; docs/models.md) in its NAVSIM (BEV latent) form: camera only, plan first,
# then a latent world model predicts the next frame's scene latents from the plan, trained by MSE against
# the latents the same backbone computes from the next frame (detached); no perception labels.
#   mapworld fit --config zoo/law.yaml            (--model.init_args.lidar=true adds the LiDAR branch)
# The CPU schedule on the embedded world's `default` profile; LAW's published recipe is nuScenes' (see
# models/law.py for the recipe used here and why).
seed_everything: 0
model:
  class_path: mapworld.models.law.LAW
  init_args:
    profile: null  # follows the data source
    image_backbone: resnet18
    lidar_backbone: resnet18
    image_weights: false
    lidar: false
    world_model_weight: 0.2  # LAW's wm_loss_weight
    lr: 3.0e-4
    weight_decay: 0.01  # LAW's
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
        future_sensors: true  # LAW's self-supervised target: the frame 0.5 s later
trainer:
  accelerator: cpu
  max_epochs: 1
  gradient_clip_val: 35  # LAW's clip
  limit_train_batches: 720  # 5 760 samples of the shuffled train split (docs/models.md: the measured time)
  val_check_interval: 0.5
  limit_val_batches: 8  # validation during training on a fixed subset of val (64 scenes); test uses the whole split
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs
      name: law
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/pdms
        mode: max
        save_last: true
