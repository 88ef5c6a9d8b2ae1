# PSPNet from segmentation_models_pytorch, random init (encoder_weights is always None).
# in/out channels come from mlnav.heuristic_contract.
name: pspnet
kwargs:
  encoder_name: mobilenet_v2 # light smp-native (torchvision) encoder; only its first 7 blocks run at depth 3
  encoder_depth: 3           # pyramid pooling at stride 8 (40×40 at 320²), logits upsampled ×8; inputs multiples of 8
  psp_out_channels: 512      # smp's default: 1×1 convs at stride 8, 35 k params more than 256 (127 k in all)
  psp_dropout: 0.2           # smp's default
