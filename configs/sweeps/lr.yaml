# mapworld leaderboard --config configs/sweeps/lr.yaml [--only ENTRY ...]
# Protocol 3's learning rate per family (docs/leaderboard.md, "Learning rates"): three points per family on a
# quarter of the budget (configs/protocols/lr_sweep.yaml), chosen on the validation subset, never on test.
# The grid is anchored at the paper's lr scaled to our batch by the square-root rule for Adam-type optimisers
# (lr x sqrt(batch / paper batch); Malladi et al. 2022, "On the SDEs and scaling rules for adaptive gradient
# algorithms"): anchor x 1, 3 and 10, since a budget of 10 000 samples is about 1/1000 of a paper's 100 epochs;
# a family whose pick is at the grid's edge gets one more point beyond it (x 30 or x 1/3), and again while the pick
# stays at the edge (x 100, ...).
# A family's pick goes into the protocol's lr (configs/protocols/curated_train.yaml, by model class; the zoo configs keep
# their demo lr); LTF follows TransFuser, DiffusionDrive-extra DiffusionDrive and MAP-only MAP-World (the same
# optimiser on the same backbone).
results: results/lr_sweep
split: val_curated
protocol: configs/protocols/lr_sweep.yaml
seeds: [0]
reference: null
entries:
  # ego_mlp: paper lr 0.0001 at batch 64, ours batch 64: anchor 0.0001
  - {name: ego_mlp_lr_1.0e-04, config: zoo/ego_mlp.yaml, set: {model.init_args.lr: 1.0e-04}}
  - {name: ego_mlp_lr_3.0e-04, config: zoo/ego_mlp.yaml, set: {model.init_args.lr: 3.0e-04}}
  - {name: ego_mlp_lr_1.0e-03, config: zoo/ego_mlp.yaml, set: {model.init_args.lr: 1.0e-03}}
  - {name: ego_mlp_lr_3.0e-03, config: zoo/ego_mlp.yaml, set: {model.init_args.lr: 3.0e-03}}  # x 30: protocol 3 picked x 10, the grid's edge
  - {name: ego_mlp_lr_1.0e-02, config: zoo/ego_mlp.yaml, set: {model.init_args.lr: 1.0e-02}}  # x 100: x 30 was still the edge
  # transfuser: paper lr 0.0001 at batch 64, ours batch 8: anchor 3.54e-05
  - {name: transfuser_lr_3.5e-05, config: zoo/transfuser.yaml, set: {model.init_args.lr: 3.5e-05}}
  - {name: transfuser_lr_1.1e-04, config: zoo/transfuser.yaml, set: {model.init_args.lr: 1.1e-04}}
  - {name: transfuser_lr_3.5e-04, config: zoo/transfuser.yaml, set: {model.init_args.lr: 3.5e-04}}
  - {name: transfuser_lr_1.1e-03, config: zoo/transfuser.yaml, set: {model.init_args.lr: 1.1e-03}}  # x 30: protocol 3 picked x 10, the grid's edge
  - {name: transfuser_lr_3.5e-03, config: zoo/transfuser.yaml, set: {model.init_args.lr: 3.5e-03}}  # x 100: x 30 was still the edge
  # law: paper lr 0.0001 at batch 64, ours batch 8: anchor 3.54e-05
  - {name: law_lr_3.5e-05, config: zoo/law.yaml, set: {model.init_args.lr: 3.5e-05}}
  - {name: law_lr_1.1e-04, config: zoo/law.yaml, set: {model.init_args.lr: 1.1e-04}}
  - {name: law_lr_3.5e-04, config: zoo/law.yaml, set: {model.init_args.lr: 3.5e-04}}
  # diffusiondrive: paper lr 0.0006 at batch 64, ours batch 8: anchor 0.000212
  - {name: diffusiondrive_lr_2.1e-04, config: zoo/diffusiondrive.yaml, set: {model.init_args.lr: 2.1e-04}, prepare: [[anchors, --k, "20", --dims, xy]]}
  - {name: diffusiondrive_lr_6.4e-04, config: zoo/diffusiondrive.yaml, set: {model.init_args.lr: 6.4e-04}, prepare: [[anchors, --k, "20", --dims, xy]]}
  - {name: diffusiondrive_lr_2.1e-03, config: zoo/diffusiondrive.yaml, set: {model.init_args.lr: 2.1e-03}, prepare: [[anchors, --k, "20", --dims, xy]]}
  # wote: paper lr 0.0001 at batch 16, ours batch 8: anchor 7.07e-05
  - {name: wote_lr_7.1e-05, config: zoo/wote.yaml, set: {model.init_args.lr: 7.1e-05}, prepare: [[anchors, --k, "64", --dims, xyh], [anchor-scores, --k, "64"]]}
  - {name: wote_lr_2.1e-04, config: zoo/wote.yaml, set: {model.init_args.lr: 2.1e-04}, prepare: [[anchors, --k, "64", --dims, xyh], [anchor-scores, --k, "64"]]}
  - {name: wote_lr_7.1e-04, config: zoo/wote.yaml, set: {model.init_args.lr: 7.1e-04}, prepare: [[anchors, --k, "64", --dims, xyh], [anchor-scores, --k, "64"]]}
  # map_world: paper lr 0.0006 at batch 256, ours batch 8: anchor 0.000106
  - {name: map_world_lr_1.1e-04, config: zoo/map_world.yaml, set: {model.init_args.lr: 1.1e-04}}
  - {name: map_world_lr_3.2e-04, config: zoo/map_world.yaml, set: {model.init_args.lr: 3.2e-04}}
  - {name: map_world_lr_1.1e-03, config: zoo/map_world.yaml, set: {model.init_args.lr: 1.1e-03}}
