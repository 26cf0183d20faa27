# Not a row of the paper: the K noise draws z^(k) fixed once (noise_seed) for training as well as evaluation, so
# the modes are learned embeddings; eq. 6 (the zoo entry) draws z ~ N(0, I) afresh every training step.
#   mapworld fit --config zoo/map_world.yaml --config configs/ablations/noise_fixed.yaml
# zoo: zoo/map_world.yaml
model:
  init_args:
    resample_noise: false
