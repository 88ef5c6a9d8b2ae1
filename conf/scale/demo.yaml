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
# Exported to models/heuristic.onnx for the planner (pipelines.export): the plain U-Net.
deploy_model: unet
train:
  # 8 epochs of random 160² windows (data.train_crop below): twice the steps of 4 whole-crop
  # epochs in the same time.
  max_epochs: 8
data:
  batch_size: 8
  train_crop: 160
  val_subset: 16        # per-epoch validation on 2 batches spread over the 40 pairs
  bn_crops: 48          # whole crops for the BatchNorm statistics of each validation
