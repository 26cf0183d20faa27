# Benchmark protocol 3 (configs/protocols/curated_train.yaml) on one GPU: the same budget, batch, lr, warm-up and
# validations as on the CPU, so a GPU run is the same experiment, faster. Full precision, so its numbers
# compare with the CPU leaderboard's (paper_gpu.yaml is the papers' own recipe instead: 100 epochs, 16-mixed).
#   mapworld leaderboard --config configs/leaderboard.yaml --overlay configs/recipes/protocol_gpu.yaml \
#       --results results/leaderboard_gpu
# One run by hand: --config zoo/<entry>.yaml --config results/leaderboard/overlays/<entry>.yaml --config this file.
# zoo: zoo/transfuser.yaml
data:
  init_args:
    num_workers: 8
trainer:
  accelerator: auto
  devices: 1
  strategy: auto
  precision: 32-true
