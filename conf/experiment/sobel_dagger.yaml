# @package _global_
# Sobel†: gradient heuristic of Abcouwer et al. 2020.
defaults:
  - override /heuristic: sobel
  - override /tree: default

experiment_name: sobel_dagger
planner:
  beta: 60.0          # s per unit of C_proxy: a pose at p = 0.5 costs 42 s (~1 m of driving)
search:
  min_ace_checks: 0     # † variants: take the first passing path
