# U-Net, the deployed model (mlnav/models/components/unet.py). build_model(name, **kwargs); in/out
# channels (3 inputs, 8 heading logits) come from mlnav.heuristic_contract, so they have one
# source.
name: unet
kwargs:
  base_channels: 12  # channels of the finest level; level l has base_channels · 2**l
  # Channels per level, finest first (depth + 1 of them), instead of base_channels · 2**l
  # (null). ONNX Runtime's x86 convolutions work on blocks of 16 channels on AVX-512 and 8 on
  # AVX2: widths that are multiples of the block cost no more than narrower ones.
  widths: null
  depth: 4           # poolings: the bottleneck's stride is 2**depth working cells
  input_stride: 2    # the working grid: 2 = 0.1 m at 0.05 m/cell (lossless space-to-depth)
  # Fixed max / min / unknown filters of the height over k × k windows before the stem
  # (mlnav/models/components/morph.py): 13 cells at 0.05 m/cell hold a wheel's footprint at
  # any of the 8 headings and are ACE's belly window; the pose refiner's wheel window, whose
  # max and unknown flag a refined U-Net then reads from these. [] = none.
  morph_kernels: [13]
