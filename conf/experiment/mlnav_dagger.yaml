# @package _global_
# MLNav†: learned ranking, threshold 0.
defaults:
  - override /heuristic: learned
  - override /tree: default

experiment_name: mlnav_dagger
planner:
  beta: 60.0          # s per unit of C_proxy: a pose at p = 0.5 costs 42 s (~1 m of driving)
search:
  min_ace_checks: 0     # † variants: take the first passing path
