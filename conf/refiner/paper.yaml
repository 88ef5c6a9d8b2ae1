# The deployed refiner at paper scale: a narrower band and MLP (a cheaper planning cycle),
# fitted on twice the crops.
defaults:
  - default
fraction: 0.1
hidden: 16
train_crops: 192
max_poses_per_crop: 60000
