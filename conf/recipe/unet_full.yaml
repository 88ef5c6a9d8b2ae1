# @package _global_
# The deployed U-Net at full scale (pipelines.train model=unet scale=full picks this file):
# the paper recipe's architecture and schedule (conf/recipe/unet_paper.yaml) on the full
# scale's 2,560 training pairs: 14 epochs, the first 10 on random 160² windows and the last 4
# on whole crops, weights averaged, compiled. dvc.yaml's refine stage then fits its pose
# refiner (conf/refiner/full.yaml), and the export deploys the pair.
model:
  kwargs:
    widths: [8, 16, 32, 64, 128]   # channels per level, finest first
data:
  train_crop: 160
  full_crop_epochs: 4
train:
  max_epochs: 14
  ema_decay: 0.999        # ~1,000 of the run's 2,240 steps
  compile: true
