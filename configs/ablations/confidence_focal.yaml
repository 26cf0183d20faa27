# Not a row of the paper, the paper's own loss: the mode confidences trained with DiffusionDrive's sigmoid focal
# loss (the zoo entry uses the softmax cross-entropy over the K modes; MAP-World choice 2, docs/models.md: the focal
# loss left the confidences at ln K on the CPU schedule).
#   mapworld fit --config zoo/map_world.yaml --config configs/ablations/confidence_focal.yaml
# zoo: zoo/map_world.yaml
model:
  init_args:
    confidence_loss: focal
