# @package _global_
# Baseline†: threshold 0, the first passing path is taken.
defaults:
  - override /heuristic: none
  - override /tree: default

experiment_name: baseline_dagger
planner:
  beta: 0.0          # C_goal ranking only
search:
  min_ace_checks: 0     # † variants: take the first passing path
