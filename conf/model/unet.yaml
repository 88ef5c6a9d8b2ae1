# U-Net, the deployed model. build_model(name, **kwargs); in/out channels (3 inputs, 8 heading
# logits) come from mlnav.heuristic_contract, not from here, so they have one source.
name: unet
kwargs:
  base_channels: 12  # at stride 2: 18 ms single-thread ORT at 320², 1.1 M params (4.5 MB)
  # Channels per level, finest first (depth + 1 of them), instead of base_channels · 2**level.
  # ORT's x86 convs work on blocks of 16 channels on AVX-512 (8 on AVX2), so on AVX-512
  # [16, 32, 48, 96, 192] runs as fast as base_channels 12 ([12, 24, 48, 96, 192]) at 320², 24
  # at the finest level ~1.7× slower; on AVX2 [8, 24, 48, 96, 192] is ~1.3× faster than 12
  # (README, Benchmarks). train.init_from widens a trained U-Net exactly (UNet.widen_from)
  # or narrows it to its most important channels, to be fine-tuned (UNet.narrow_from).
  widths: null
  depth: 4           # bottleneck stride 2**depth cells of the working grid (1.6 m at stride 2)
  up_mode: transpose # learned 2×2 upsampling as in the original; "bilinear" is ~1 ms faster
  input_stride: 2    # work on a 0.1 m grid: ACE varies over ±5 cells
  resample: shuffle  # lossless space-to-depth in, depth-to-space out ("average": pool + bilinear)
  # Fixed max / min / unknown filters of the height over k × k windows before the stem (ACE's
  # own first stage; mlnav/models/components/morph.py): 11 cells ~ ACE's 0.25 m-radius wheel
  # and belly windows at 0.05 m/cell. At paper scale +4.4 points of validation accuracy in a
  # matched pilot, +4 ms ORT single-thread at 320². [] = none.
  morph_kernels: [11]
  # How their min treats occluded cells: "measured" (measured cells only) or "ace" (ACE's own
  # rules: bridged near seen terrain, else at most the hole depth below it; the min is then
  # ACE's wheel minimum exactly, components/morph.py). pipelines.train fills the rules from
  # the dataset; a warm start may switch the mode (no weight depends on it).
  morph_occluded: measured
  # Residual dilated 3×3 blocks on the last decoder feature (working grid), one per entry:
  # dilation in working cells, 11 ≈ the wheel spacing at 0.1 m (components/unet.py:
  # ContextBlock). Each adds ~1.7 ms ORT single-thread at 320². A block grown over a trained
  # U-Net starts as the identity (train.init_from). [] = none.
  context_dilations: []
  # Hidden units of a per-cell MLP head on the working grid (0 = linear 1 × 1 head). A linear
  # head makes each working cell's 32 logits (4 cells × 8 headings) linear in base_channels
  # features; ≥ 2·base_channels units can hold a trained linear head exactly, so
  # train.init_from grows one over a trained U-Net (components/unet.py: grow_head_from).
  head_hidden: 0
  # Hidden units of a per-heading footprint correction (0 = none; components/footprint.py):
  # ACE's bogie, rocker, roll and pitch wheel-pair height differences at the rover's own wheel
  # offsets (pipelines.train fills them from the dataset), through a small MLP shared by the 8
  # headings, added to that heading's logits. Grows over a trained U-Net (train.init_from).
  # 16 units: +0.15 points of paper-scale validation accuracy in a matched warm start, but
  # ~1.5x the ORT single-thread latency (+12 ms at 320²): over the 25 ms budget, so 0 here.
  footprint_hidden: 0
  # The correction also reads each belly window's max at its offset per heading (ACE's
  # clearance terrain). Per-pose classifiers on ACE's values gained most from these
  # (benchmarks/bench_footprint_features.py: 90.7 -> 94.2 % on the working grid).
  footprint_belly: false
