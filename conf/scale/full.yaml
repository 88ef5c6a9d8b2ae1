# @package _global_
# The scale of the shipped heuristic (pretrained/): the paper's recipe on one CPU machine, in
# hours on 2 cores. 3,200 pairs on 400 synthetic terrains (2,560 train / 640 val), the deployed
# U-Net by conf/recipe/unet_full.yaml with its pose refiner (conf/refiner/full.yaml), and
# every variant of Table I on conf/eval/full.yaml's 30 test terrains per class.
scale_name: full
deploy_model: unet_refined
terrain:
  size_m: 40.0
  resolution: 0.05
dataset:
  n_terrains: 400
  n_pairs: 3200
  n_val_pairs: 640
  crop_size: 320
  pairs_per_shard: 64
  workers: 2
train:
  max_epochs: 12
  patience: 6
data:
  batch_size: 16
  train_crop: 160       # random 160² windows of the 320² crops: a quarter of the compute
  val_subset: 160       # 10 batches spread over the 640 pairs; metrics.json scores them all
  num_workers: 1
