# mapworld leaderboard --config configs/leaderboard_mode_selection.yaml
# Issue 22's measurement: MAP-World and MAP-only, 2 seeds each, on the zoo's CPU schedule, tested on the whole
# test split with the metric suite's mode-selection diagnostics (docs/models.md: "Mode noise, confidence and the
# world model's target"). The paired difference MAP-World - MAP-only is the table's reference column.
results: results/mode_selection
split: test
seeds: [0, 1]
reference: map_world
overlays: []
entries:
  - {name: map_only, config: zoo/map_only.yaml}
  - {name: map_world, config: zoo/map_world.yaml}
