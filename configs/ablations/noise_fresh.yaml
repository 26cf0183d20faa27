# Not a row of the paper: eq. 6 read literally, z^(k) ~ N(0, I) drawn afresh for every sample and mode at every
# training step (evaluation keeps the K draws of noise_seed). Measured to leave the modes collapsed, which is why
# the zoo entry fixes the draws (docs/models.md, "Mode noise, confidence and the world model's target").
#   mapworld fit --config zoo/map_world.yaml --config configs/ablations/noise_fresh.yaml
# zoo: zoo/map_world.yaml
model:
  init_args:
    resample_noise: true
