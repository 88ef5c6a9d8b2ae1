# @package _global_
# MLNav: alpha·C_goal + beta·C_proxy from the ONNX U-Net, threshold 275.
defaults:
  - override /heuristic: learned
  - override /tree: default

experiment_name: mlnav
planner:
  beta: 60.0          # s per unit of C_proxy: a pose at p = 0.5 costs 42 s (~1 m of driving)
search:
  min_ace_checks: 275   # ENav's minimum ACE threshold (docs/concepts.md)
