# A control, not a row of the paper: noise factor 0, so every mode query is q~ + psi(0) and the K modes
# are copies of one trajectory (the mode collapse `tab:noise` and eq. 6 imply); compare its coverage of
# the true futures with zoo/map_world.yaml (docs/models.md).
#   mapworld fit --config zoo/map_world.yaml --config configs/ablations/noise_0.yaml
# zoo: zoo/map_world.yaml
model:
  init_args:
    noise_scale: 0.0
