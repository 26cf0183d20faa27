# mapworld leaderboard --config configs/leaderboard_ablations.yaml [--quick]
# The paper's ablation tables of MAP-World (the MAP-World paper, arXiv 2511.20156), each row an overlay of
# configs/ablations/ on zoo/map_world.yaml, trained and tested like the main leaderboard (docs/leaderboard.md).
results: results/ablations
split: test_curated
protocol: configs/protocols/curated_train.yaml  # benchmark protocol 3, as the main leaderboard
seeds: [0, 1]
reference: map_world
overlays: []
entries:
  - {name: map_world, config: zoo/map_world.yaml, table: [tab:decoder, tab:noise]}
  - {name: masktoken_1_mask_single, config: [zoo/map_world.yaml, configs/ablations/masktoken_1_mask_single.yaml], table: tab:masktoken}
  - {name: masktoken_2_nomask_single, config: [zoo/map_world.yaml, configs/ablations/masktoken_2_nomask_single.yaml], table: tab:masktoken}
  - {name: masktoken_3_nomask_pi_k4, config: [zoo/map_world.yaml, configs/ablations/masktoken_3_nomask_pi_k4.yaml], table: tab:masktoken}
  - {name: masktoken_4_mask_pi_k4, config: [zoo/map_world.yaml, configs/ablations/masktoken_4_mask_pi_k4.yaml], table: tab:masktoken}
  - {name: masktoken_5_mask_pi_k8, config: [zoo/map_world.yaml, configs/ablations/masktoken_5_mask_pi_k8.yaml], table: tab:masktoken}
  - {name: masktoken_6_mask_pi_k10, config: [zoo/map_world.yaml, configs/ablations/masktoken_6_mask_pi_k10.yaml], table: [tab:masktoken, tab:decoder]}
  - {name: mode_map_only_k4, config: [zoo/map_world.yaml, configs/ablations/mode_map_only_k4.yaml], table: tab:mode}
  - name: diffusiondrive
    config: zoo/diffusiondrive.yaml
    prepare: [[anchors, --k, "20", --dims, xy]]
    table: tab:mode
  - {name: diffusiondrive_extra, config: zoo/diffusiondrive_extra.yaml, table: tab:mode}
  - {name: ts_4s_k8, config: [zoo/map_world.yaml, configs/ablations/ts_4s_k8.yaml], table: tab:ts}
  - {name: ts_2s_4s_k8, config: [zoo/map_world.yaml, configs/ablations/ts_2s_4s_k8.yaml], table: tab:ts}
  - {name: noise_0, config: [zoo/map_world.yaml, configs/ablations/noise_0.yaml], table: tab:noise}
  - {name: noise_3, config: [zoo/map_world.yaml, configs/ablations/noise_3.yaml], table: tab:noise}
  - {name: noise_5, config: [zoo/map_world.yaml, configs/ablations/noise_5.yaml], table: tab:noise}
quick:
  seeds: [0]
  protocol: configs/protocols/quick.yaml
