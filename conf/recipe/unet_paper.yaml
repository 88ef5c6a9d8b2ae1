# @package _global_
# The deployed U-Net at paper scale (pipelines.train model=unet scale=paper picks this file):
# the final architecture trained directly, 10 epochs of 160² windows then 4 of whole crops,
# weights averaged, compiled (the per-epoch validation on 160 spread pairs is the scale's:
# conf/scale/paper.yaml). dvc.yaml's refine stage then fits its pose refiner
# (conf/refiner/paper.yaml), and the export deploys the pair (conf/scale/paper.yaml:
# deploy_model).
model:
  kwargs:
    widths: [8, 16, 32, 64, 128]   # channels per level, finest first
data:
  train_crop: 160         # random 160² windows of the 320² crops
  full_crop_epochs: 4     # the last 4 of train.max_epochs on whole crops
train:
  max_epochs: 14
  ema_decay: 0.999        # validation, checkpoints and the export see the weight average
  compile: true
