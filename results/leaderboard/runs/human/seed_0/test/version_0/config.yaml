# lightning.pytorch==2.6.6
seed_everything: 0
trainer:
  accelerator: cpu
  strategy: auto
  devices: auto
  num_nodes: 1
  precision: null
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: results/leaderboard/runs/human/seed_0
      name: test
      version: 0
      prefix: ''
      flush_logs_every_n_steps: 100
  callbacks: null
  fast_dev_run: false
  max_epochs: 2
  min_epochs: null
  max_steps: -1
  min_steps: null
  max_time: null
  limit_train_batches: null
  limit_val_batches: null
  limit_test_batches: null
  limit_predict_batches: null
  overfit_batches: 0.0
  val_check_interval: 0.3333333333333333
  check_val_every_n_epoch: 1
  num_sanity_val_steps: null
  log_every_n_steps: null
  enable_checkpointing: null
  enable_progress_bar: false
  enable_model_summary: null
  accumulate_grad_batches: 1
  gradient_clip_val: null
  gradient_clip_algorithm: null
  deterministic: null
  benchmark: null
  inference_mode: true
  use_distributed_sampler: true
  profiler: null
  detect_anomaly: false
  barebones: false
  plugins: null
  sync_batchnorm: false
  reload_dataloaders_every_n_epochs: 0
  default_root_dir: null
  enable_autolog_hparams: true
  model_registry: null
model:
  class_path: mapworld.models.reference.HumanLog
  init_args:
    human_penalty_filter: true
    max_scored_modes: 6
    bev_images: 4
    lr: 0.0001
    weight_decay: 0.0
    lr_schedule: constant
    warmup_steps: 0
    warmup_epochs: 0.0
    schedule_epochs: null
data:
  class_path: mapworld.data.datamodule.DrivingDataModule
  init_args:
    source:
      class_path: mapworld.data.datamodule.WorldSource
      init_args:
        world:
          seed: 0
          train_size: 20000
          val_size: 2000
          test_size: 2000
          ood_size: 2000
          train_curated_size: 5000
          val_curated_size: 512
          test_curated_size: 2000
          scenario_weights:
            intersection_turn: 0.16
            lane_change: 0.12
            stop_and_go: 0.13
            red_light: 0.13
            pedestrian_crossing: 0.1
            overtake_static: 0.12
            curve: 0.17
            cruise: 0.07
          k_gt: 6
          future_bev_horizons:
          - 2.0
          - 4.0
          max_agents: 64
          stats:
            speed_limit:
            - 8.0
            - 15.0
            lane_width:
            - 3.3
            - 3.8
            lanes_per_direction:
            - 0.3
            - 0.35
            - 0.25
            - 0.1
            curve_radius:
            - 35.0
            - 130.0
            vehicle_density:
            - 0.6
            - 2.0
            pedestrians:
            - 2.0
            - 8.0
            aggressiveness:
            - 0.0
            - 1.0
            desired_speed_factor:
            - 0.8
            - 1.1
            parked_probability: 0.4
            shoulder_width:
            - 0.5
            - 1.0
            corner_radius:
            - 6.0
            - 12.0
          ood_stats:
            speed_limit:
            - 12.0
            - 19.0
            lane_width:
            - 3.0
            - 3.4
            lanes_per_direction:
            - 0.1
            - 0.25
            - 0.35
            - 0.3
            curve_radius:
            - 28.0
            - 70.0
            vehicle_density:
            - 1.8
            - 3.5
            pedestrians:
            - 6.0
            - 16.0
            aggressiveness:
            - 0.4
            - 1.0
            desired_speed_factor:
            - 0.85
            - 1.2
            parked_probability: 0.7
            shoulder_width:
            - 0.5
            - 1.0
            corner_radius:
            - 6.0
            - 12.0
          curation:
            decision_share: 0.5
            cause_range: 80.0
            solved_pdms: 0.8
            expert_min_pdms: 0.8
            max_candidates: 200
        profile: default
        sensors: false
        future_sensors: false
        cache:
          test: results/cache/test-663dcf90404e1aaa
          test_curated: results/cache/test_curated-ff044b24e5c9e455
          val_curated: results/cache/val_curated-021bc44aadafc02a
    batch_size: 16
    num_workers: 0
    pin_memory: null
    seed: 0
    train_split: train_curated
    val_split: val_curated
    test_split: test_curated
recipe: zoo
save_every_n_steps: 25
progress_every_n_steps: 10
init_from: null
optimizer: null
lr_scheduler: null
ckpt_path: null
verbose: true
weights_only: null
