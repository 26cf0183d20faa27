# Weights & Biases instead of local CSV files (needs `pip install -e ".[wandb]"`). Layer it on any zoo
# entry, for example:  mapworld fit --config zoo/transfuser.yaml --config configs/logger/wandb.yaml
# Offline unless you opt in: runs are written under outputs/wandb/ and uploaded later with
# `wandb sync outputs/wandb/offline-run-*`; after `wandb login`, add
# --trainer.logger.init_args.offline=false to stream them. Scores, BEV images and the resolved config
# go to the run.
# zoo: zoo/ego_mlp.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: mapworld
      save_dir: outputs
      offline: true
