# @package _global_
# Seconds, for tests and CI: a coarser map and a handful of pairs.
scale_name: test
deploy_model: unet      # exported for the planner (pipelines.export)
terrain:
  size_m: 26.0
  resolution: 0.1       # halves every side in cells; ACE windows shrink accordingly
dataset:
  n_terrains: 4
  n_pairs: 8
  n_val_pairs: 2
  crop_size: 160        # 16 m at 0.1 m/cell
  pairs_per_shard: 2
  workers: 1
  edge_margin_m: 9.0
train:
  max_epochs: 2
  patience: 2
  threads: 1            # tests run 2 at once (pytest -n 2): one torch thread each
  deterministic: true
data:
  batch_size: 2
  num_workers: 0
