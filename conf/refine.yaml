# python -m pipelines.refine checkpoint=models/unet/best.ckpt out_dir=models/unet_refined
#   dataset_dir=data/dataset [scale=demo|full|paper] [refiner.fraction=0.2 refiner.hidden=32 ...]
# Fits a pose refiner (conf/refiner/) on a trained U-Net. Writes out_dir/best.ckpt (the U-Net
# and the refiner, mlnav/models/components/refined_unet.py: read by pipelines.export and
# pipelines.compare as any checkpoint) and out_dir/metrics.json (the whole validation split).
defaults:
  - scale: demo          # its refiner settings: conf/refiner/<scale>.yaml
  - refiner: ${scale}
  - _self_

checkpoint: ???          # best.ckpt of `python -m pipelines.train model=unet`
out_dir: ???
dataset_dir: data/dataset   # the network's own dataset (its hash is checked)
batch_size: 8            # crops per batch of the final validation
val_subset: null         # score only this many validation pairs, spread over the split (null: all)
threads: 2
seed: 0                  # the MLP's initial weights, the fitted poses drawn, its batches

hydra:
  run:
    dir: outputs/refine/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
