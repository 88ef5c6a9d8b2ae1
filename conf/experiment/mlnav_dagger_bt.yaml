# @package _global_
# MLNav† (BT): branching +4 per depth, 4,050 paths.
defaults:
  - override /heuristic: learned
  - override /tree: bt

experiment_name: mlnav_dagger_bt
planner:
  beta: 60.0          # s per unit of C_proxy: a pose at p = 0.5 costs 42 s (~1 m of driving)
search:
  min_ace_checks: 0     # † variants: take the first passing path
