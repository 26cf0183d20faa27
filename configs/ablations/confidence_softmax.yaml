# Not a paper ablation: the mode confidences trained with the softmax cross-entropy over the K
# modes instead of DiffusionDrive's sigmoid focal loss (MAP-World choice 2; docs/models.md).
model:
  init_args:
    confidence_loss: softmax
