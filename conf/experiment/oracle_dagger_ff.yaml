# @package _global_
# Oracle†-FF: Oracle† with fail-first ACE order, the lower bound MLNav†-FF is measured against.
defaults:
  - override /heuristic: oracle
  - override /tree: default

experiment_name: oracle_dagger_ff
planner:
  beta: 60.0          # s per unit of C_proxy: a pose at p = 0.5 costs 42 s (~1 m of driving)
search:
  min_ace_checks: 0     # † variants: take the first passing path
  pose_order: risk      # fail-first (mlnav/planner/enav.py)
