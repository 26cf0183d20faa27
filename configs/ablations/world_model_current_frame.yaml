# Not a row of the paper: the world model's target is the current frame's BEV map with the future agents
# (targets.future_bev_semantic, the same for every candidate) instead of the future frame's map in the expert's
# pose at T_f (eq. 12's B_semantic^(T_f), targets.future_frame_bev_semantic): the control that shows why the
# path integral needs the paper's target (mapworld bench world-model-target, docs/models.md).
#   mapworld fit --config zoo/map_world.yaml --config configs/ablations/world_model_current_frame.yaml
# zoo: zoo/map_world.yaml
model:
  init_args:
    world_model_target: current_frame
