# @package _global_
# MLNav† (VLT): 11 turns, 15 × 1 m, 11 × 2 m, 7 × 3 m arcs.
defaults:
  - override /heuristic: learned
  - override /tree: vlt

experiment_name: mlnav_dagger_vlt
planner:
  beta: 60.0          # s per unit of C_proxy: a pose at p = 0.5 costs 42 s (~1 m of driving)
search:
  min_ace_checks: 0     # † variants: take the first passing path
