# python -m pipelines.refine checkpoint=models/unet/best.ckpt out_dir=models/unet_refined
#   dataset_dir=data/dataset [fraction=0.2 hidden=32 ...]
# Fits a PoseRefiner (mlnav/models/components/pose_refiner.py) on a trained U-Net: a per-pose
# MLP on ACE's own first-stage values at the heading's exact wheel and belly offsets, run on
# the poses whose U-Net logit lies near the decision. Writes out_dir/best.ckpt (the U-Net and
# the refiner, read by pipelines.export and pipelines.compare as any checkpoint) and
# out_dir/metrics.json (the whole validation split).
checkpoint: ???          # best.ckpt of `python -m pipelines.train model=unet`
out_dir: ???
dataset_dir: data/dataset   # the network's own dataset (its hash is checked)
# Share of the interior poses of the training crops the MLP decides: sets tau, the band of
# logits around the decision. Paper scale, session 18: 5 / 10 / 20 / 30 % hold 27 / 49 / 76 /
# 90 % of unet_paper_s17_measured's errors (benchmarks/bench_refiner_band.py) and gave 93.95 /
# 95.68 / 97.60 / 98.37 % validation accuracy on 160 spread pairs (the U-Net alone: 91.84).
# Session 20's graph costs ~3.3 ms + 0.2-0.3 us per decided pose on session 15's AVX2 CPU
# (benchmarks/bench_refiner_cost.py; the median crop decides ~3 % of its poses at 0.1). 0.2:
# the accuracy target with a margin; 0.1 meets it at paper scale within the latency target
# over a narrowed U-Net (README, Session 20).
fraction: 0.2
# Decide at most this many poses per crop, the band's nearest the decision (null: the whole
# band). The band's size follows the terrain (from a handful of poses to a third of them on a
# rock field), and with it the refiner's cost; a cap bounds the slowest planning cycles for
# the accuracy of the hardest crops. The fit and the validation below apply it too. Paper
# scale, session 19: 60000 at fraction 0.2 cut the slowest crop from 285 to 92 ms and the
# accuracy on 160 pairs from 97.60 to 94.62 % (the errors crowd into the hard crops).
max_poses: null
hidden: 32               # units of each hidden layer of the MLP
layers: 2
train_crops: 96          # training crops spread over the split: tau and the fitted poses
max_poses_per_crop: 40000
epochs: 6
fit_batch: 4096
lr: 3.0e-3
batch_size: 8            # crops per batch of the final validation
val_subset: null         # score only this many validation pairs, spread over the split (null: all)
threads: 2
seed: 0

hydra:
  run:
    dir: outputs/refine/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
