# SegNet (hand-written; smp has none). in/out channels come from mlnav.heuristic_contract.
name: segnet
kwargs:
  base_channels: 16  # 0.59 M params, the U-Net's order of size, for a like-for-like comparison
  depth: 4           # same pooling depth as the U-Net; inputs must be multiples of 16
  convs_per_stage: 2 # VGG-SegNet's first stages use 2; 3 costs 50% more for little receptive field
