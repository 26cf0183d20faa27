# Not a row of the paper: the mode confidences trained with the softmax cross-entropy over the K modes
# instead of DiffusionDrive's sigmoid focal loss (MAP-World choice 2; docs/models.md: measured, and worse).
#   mapworld fit --config zoo/map_world.yaml --config configs/ablations/confidence_softmax.yaml
# zoo: zoo/map_world.yaml
model:
  init_args:
    confidence_loss: softmax
