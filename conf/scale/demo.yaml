# @package _global_
# Minutes on 2 CPU cores: the paper's resolution and crop, a few dozen terrains.
scale_name: demo
terrain:
  size_m: 40.0
  resolution: 0.05
dataset:
  n_terrains: 24
  n_pairs: 192
  n_val_pairs: 40
  crop_size: 320
  pairs_per_shard: 32
  workers: 2
train:
  max_epochs: 4         # 1.7-3 min per network on 2 cores: the whole dvc repro fits 20 minutes
data:
  batch_size: 8
