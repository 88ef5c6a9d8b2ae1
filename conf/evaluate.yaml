# Monte Carlo evaluation of one planner variant (paper Table I; mlnav/sim/montecarlo.py):
#   python -m pipelines.evaluate experiment=mlnav_dagger [scale=test|demo|full|paper] [runner=ray]
#   python -m pipelines.evaluate -m experiment=baseline,mlnav,baseline_dagger,mlnav_dagger
#   python -m pipelines.evaluate -m experiment=mlnav_dagger planner.beta=20,60,180 \
#       'eval.name=${experiment_name}_beta${planner.beta}'          (a sensitivity sweep)
#   python -m pipelines.evaluate terrain=dem terrain.path=FILE terrain.resolution=1.0 ...
#   python -m pipelines.evaluate terrain=real experiment=mlnav_dagger   (the real-DEM windows)
# Results: <eval.out_dir>/trials.csv (one row per trial), aggregate.json (per terrain class,
# 95 % CIs); pipelines.report gathers every variant into Table I.
defaults:
  - dataset: default      # the training dataset's seeds, checked disjoint from the test seeds
  - scale: demo
  - terrain: suite        # after scale: a DEM's resolution is its own, not the scale's
  - rover: perseverance
  - ace: default
  - perception: default
  - sim: default           # conf/sim: cycle, timeouts, slip and localization error
  - tree: default
  - planner: default
  - heuristic: none
  - eval: ${scale}        # conf/eval/<scale>.yaml: how many terrains, pairs, distances
  - runner: local
  - _self_
  - experiment: baseline

search:
  min_ace_checks: 275     # ENav's minimum ACE checks per cycle (experiments override)
  budget_checks: 20000    # per cycle; then "no path" this cycle unless one passed
  pose_order: driving     # inside a path: driving (ENav), or risk (fail-first by the heuristic)

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/evaluate/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
