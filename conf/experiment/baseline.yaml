# @package _global_
# Baseline ENav: C_goal ranking, minimum 275 ACE pose checks per cycle.
defaults:
  - override /heuristic: none
  - override /tree: default

experiment_name: baseline
planner:
  beta: 0.0          # C_goal ranking only
search:
  min_ace_checks: 275   # ENav's minimum ACE threshold (docs/concepts.md)
