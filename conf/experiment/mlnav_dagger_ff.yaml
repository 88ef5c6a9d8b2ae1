# @package _global_
# MLNav†-FF (ours, beyond the paper): MLNav† whose heuristic also orders the ACE checks inside
# each path, riskiest pose first; a path with a known failing pose needs no check.
defaults:
  - override /heuristic: learned
  - override /tree: default

experiment_name: mlnav_dagger_ff
planner:
  beta: 60.0          # s per unit of C_proxy: a pose at p = 0.5 costs 42 s (~1 m of driving)
search:
  min_ace_checks: 0     # † variants: take the first passing path
  pose_order: risk      # fail-first (mlnav/planner/enav.py)
