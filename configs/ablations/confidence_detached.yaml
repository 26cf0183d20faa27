# Not a row of the paper: the mode confidences read detached mode features, so their loss does not reshape the
# modes (MAP-World choice 2, docs/models.md: measured, the confidences stayed uniform in evaluation).
#   mapworld fit --config zoo/map_world.yaml --config configs/ablations/confidence_detached.yaml
# zoo: zoo/map_world.yaml
model:
  init_args:
    detach_confidence: true
