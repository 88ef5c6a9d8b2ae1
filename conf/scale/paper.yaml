# @package _global_
# The paper's dataset: 12,000 pairs on 1,500 synthetic terrains, 9,500 train / 2,500 val.
scale_name: paper
# Exported to models/heuristic.onnx for the planner (pipelines.export): the U-Net with its
# pose refiner (pipelines.refine, conf/refiner/paper.yaml), trained by conf/recipe/unet_paper.yaml.
deploy_model: unet_refined
terrain:
  size_m: 40.0
  resolution: 0.05
dataset:
  n_terrains: 1500
  n_pairs: 12000
  n_val_pairs: 2500
  crop_size: 320
  pairs_per_shard: 96
  workers: 2            # raise on a bigger machine: dataset.workers=16
train:
  max_epochs: 60
  patience: 10
data:
  batch_size: 16
  val_subset: 160       # 10 batches spread over the 2,500 pairs: a 16th of the whole split
  num_workers: 4
