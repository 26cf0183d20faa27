# `tab:masktoken` of the MAP-World paper, arXiv 2511.20156: row 6, mask tokens, path integral over Traj-World = K = 10 modes; 2 decoder layers.
# It is also `tab:decoder`'s 2-layer row (the paper's two rows are the same configuration)
#   mapworld fit --config zoo/map_world.yaml --config configs/ablations/masktoken_6_mask_pi_k10.yaml
# zoo: zoo/map_world.yaml
model:
  init_args:
    trajectory_decoder_layers: 2
    world_model_mask_tokens: true
    path_integral: true
    num_modes: 10
