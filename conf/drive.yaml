# python -m pipelines.drive experiment=mlnav terrain=complex seed=3 [video=true]
# python -m pipelines.drive terrain=dem terrain.path=FILE 'terrain.crop=[x0,y0,w,h]' \
#     terrain.rocks.k=0.05 experiment=baseline        (a real DEM: conf/terrain/dem.yaml)
defaults:
  - terrain: complex
  - rover: perseverance
  - ace: default
  - perception: default
  - sim: default           # conf/sim: cycle, timeouts, slip and localization error
  - tree: default
  - planner: default
  - heuristic: none
  - _self_
  - experiment: baseline

seed: 3
terrain:
  size_m: 70.0            # room for a 30-60 m drive with perception margins (synthetic
                          # terrains; a DEM's size is its crop or window)
search:
  min_ace_checks: 275     # ENav's minimum ACE checks per cycle (experiments override)
  budget_checks: 20000    # per cycle; then "no path" this cycle unless one passed
  pose_order: driving     # inside a path: driving (ENav), or risk (fail-first by the heuristic)
drive:
  min_distance_m: 30.0    # start-goal distance drawn in [min, max] (docs/evaluation.md)
  max_distance_m: 60.0
  edge_margin_m: 6.0      # start and goal this far inside the terrain
  start: null             # [x, y, psi] (m, rad; a DEM: its crop's frame) to fix the start;
  goal: null              # [x, y]; both null = sampled from the seed
video: false
out_dir: reports/drives
threads: 1                # ONNX Runtime / OpenCV threads for the planner

hydra:
  run:
    dir: outputs/drive/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
