# `tab:noise` of ../shared/paper/map_world.tex: noise factor 5
#   mapworld fit --config zoo/map_world.yaml --config configs/ablations/noise_5.yaml
# zoo: zoo/map_world.yaml
model:
  init_args:
    noise_scale: 5.0
