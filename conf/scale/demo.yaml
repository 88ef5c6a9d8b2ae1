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
  # 8 epochs of random 160² windows (data.train_crop below): twice the steps of 4 whole-crop
  # epochs in the same time. Session 8's make demo: U-Net 89.4 % validation accuracy in 125 s,
  # against 78.7 % in 123 s from 4 whole-crop epochs (README, Table II at demo scale).
  max_epochs: 8
data:
  batch_size: 8
  train_crop: 160
