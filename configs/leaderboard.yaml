# mapworld leaderboard --config configs/leaderboard.yaml [--quick]
# Every entry x seed is trained on benchmark protocol 3 (configs/protocols/curated_train.yaml: the same 10 000
# training samples, two epochs over 5 000 train_curated scenes, warm-up + cosine, 6 validations on 512
# val_curated scenes; each zoo config's own model and batch, the protocol's lr) and tested on test_curated with
# the same metric suite; finished runs are kept (an interrupted leaderboard resumes). docs/leaderboard.md.
results: results/leaderboard
split: test_curated
protocol: configs/protocols/curated_train.yaml
seeds: [0, 1]
reference: map_world  # the entry every other one is compared with, scene by scene (paired bootstrap)
also_test: [test]     # the same checkpoints on the uncurated test split: how much curation changes the gaps
compare: [[transfuser, ego_mlp], [ltf, ego_mlp], [map_world, diffusiondrive], [map_world, transfuser]]  # seeds resampled too
overlays: []          # configs layered on every entry, after its own (e.g. a data overlay)
entries:
  - {name: human, config: zoo/human.yaml}
  - {name: constant_velocity, config: zoo/constant_velocity.yaml}
  - {name: pdm_closed, config: zoo/pdm_closed.yaml}
  - {name: ego_mlp, config: zoo/ego_mlp.yaml}
  - {name: transfuser, config: zoo/transfuser.yaml, seeds: [0, 1, 2]}
  - {name: ltf, config: zoo/ltf.yaml}
  - {name: law, config: zoo/law.yaml}
  - name: diffusiondrive
    config: zoo/diffusiondrive.yaml
    prepare: [[anchors, --k, "20", --dims, xy]]
    seeds: [0, 1, 2]
  - {name: diffusiondrive_extra, config: zoo/diffusiondrive_extra.yaml}
  - name: wote
    config: zoo/wote.yaml
    prepare: [[anchors, --k, "64", --dims, xyh], [anchor-scores, --k, "64"]]
  - {name: map_only, config: zoo/map_only.yaml, seeds: [0, 1, 2]}
  - {name: map_world, config: zoo/map_world.yaml, seeds: [0, 1, 2]}
# --quick: one seed on the quick protocol (320 training samples, 2 validations on 16 scenes, 200 test scenes)
quick:
  seeds: [0]
  protocol: configs/protocols/quick.yaml
