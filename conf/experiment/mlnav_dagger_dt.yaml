# @package _global_
# MLNav† (DT): a third 3 m layer, 9 m horizon.
defaults:
  - override /heuristic: learned
  - override /tree: dt

experiment_name: mlnav_dagger_dt
planner:
  beta: 60.0          # s per unit of C_proxy: a surely-failing pose costs 60 s (~2.5 m of driving)
search:
  min_ace_checks: 0     # † variants: take the first passing path
heuristic:
  # The 9 m tree reaches past the network's 16 m crop (±8 m): scored as failing (1, the
  # default), those poses penalised the long straight paths the third layer adds, and the
  # ranking sent the rover on curls. Scored 0, the proxy ranks by what the network sees.
  outside_score: 0.0
