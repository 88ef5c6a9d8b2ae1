# @package _global_
# MLNav† (DT): a third 3 m layer, 9 m horizon.
defaults:
  - override /heuristic: learned
  - override /tree: dt

experiment_name: mlnav_dagger_dt
planner:
  beta: 60.0          # s per unit of C_proxy: a pose at p = 0.5 costs 42 s (~1 m of driving)
search:
  min_ace_checks: 0     # † variants: take the first passing path
