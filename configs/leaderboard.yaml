# mapworld leaderboard --config configs/leaderboard.yaml [--quick]
# Every entry x seed is trained on its zoo config's own CPU schedule and tested on the same split with the
# same metric suite; finished runs are kept (an interrupted leaderboard resumes). docs/leaderboard.md.
results: results/leaderboard
split: test
seeds: [0, 1]
reference: map_world  # the entry every other one is compared with, scene by scene (paired bootstrap)
overlays: []          # configs layered on every entry, after its own (e.g. a data overlay)
entries:
  - {name: human, config: zoo/human.yaml}
  - {name: constant_velocity, config: zoo/constant_velocity.yaml}
  - {name: pdm_closed, config: zoo/pdm_closed.yaml}
  - {name: ego_mlp, config: zoo/ego_mlp.yaml}
  - {name: transfuser, config: zoo/transfuser.yaml}
  - {name: ltf, config: zoo/ltf.yaml}
  - {name: law, config: zoo/law.yaml}
  - name: diffusiondrive
    config: zoo/diffusiondrive.yaml
    prepare: [[anchors, --k, "20", --dims, xy]]
  - {name: diffusiondrive_extra, config: zoo/diffusiondrive_extra.yaml}
  - name: wote
    config: zoo/wote.yaml
    prepare: [[anchors, --k, "64", --dims, xyh], [anchor-scores, --k, "64"]]
  - {name: map_only, config: zoo/map_only.yaml}
  - {name: map_world, config: zoo/map_world.yaml}
# --quick: one seed, the overlay's short schedule, a small train subset and 200 test scenes
quick:
  seeds: [0]
  overlays: [configs/leaderboard_quick.yaml]
