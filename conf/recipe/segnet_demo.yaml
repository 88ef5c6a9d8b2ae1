# @package _global_
# SegNet at demo scale (pipelines.train model=segnet scale=demo picks this file): half its
# channels. SegNet keeps the full 0.05 m grid through its first stage, so its default width
# costs 4x the U-Net's training step; at 8 channels it trains in the demo's minutes.
model:
  kwargs:
    base_channels: 8
