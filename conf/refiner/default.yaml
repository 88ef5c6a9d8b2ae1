# The pose refiner of a trained U-Net (mlnav/models/components/pose_refiner.py) and its fit
# (mlnav/models/refine.py): a per-pose MLP on ACE's own first-stage values at the heading's
# exact wheel and belly offsets, run on the poses whose U-Net logit lies near the decision.
# Share of the interior poses of the training crops the MLP decides: sets tau, the half-width
# of the band of logits around the decision (a quantile of |logit − decision| on those crops).
# A larger share decides more of the U-Net's errors and costs more per planning cycle.
fraction: 0.2
# Decide at most this many poses per crop, the band's nearest the decision (null: the whole
# band). The band's size follows the terrain, and with it the refiner's cost; a cap bounds the
# slowest planning cycles at the accuracy of the hardest crops. The fit and the validation
# apply it too.
max_poses: null
hidden: 32               # units of each hidden layer of the MLP
layers: 2                # hidden layers
train_crops: 96          # training crops spread over the split: tau and the fitted poses
max_poses_per_crop: 40000  # fitted poses drawn per crop at most
epochs: 6                # of the MLP's fit (Adam, cosine per step)
fit_batch: 4096          # poses per step
lr: 3.0e-3
