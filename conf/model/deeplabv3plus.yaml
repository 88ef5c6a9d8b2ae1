# DeepLabV3+ from segmentation_models_pytorch, random init (encoder_weights is always None).
# in/out channels come from mlnav.heuristic_contract.
name: deeplabv3plus
kwargs:
  encoder_name: mobilenet_v2   # light smp-native (torchvision) encoder: 2.2 M of the 3.2 M params
  encoder_output_stride: 16    # inputs must be multiples of 16; 8 would run the ASPP on 4× the cells
  decoder_channels: 128        # smp's 256 adds 1.2 M params (4.4 M in all) for 8 output channels
  decoder_atrous_rates: [6, 12, 18] # DeepLabV3's rates for stride 16; smp's (12, 24, 36) overshoot the 20×20 map of a 320² crop
