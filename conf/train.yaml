# python -m pipelines.train model=unet scale=demo
# python -m pipelines.train -m model=unet,segnet,deeplabv3plus,pspnet scale=demo  (comparison)
defaults:
  - model: unet
  - _self_
  - scale: demo     # after _self_: a scale overrides the train/data values below

data:
  dir: data/dataset       # made by pipelines.make_dataset
  batch_size: 8
  num_workers: 1          # HDF5 reading in a worker process overlaps the CPU training step
  augment: true           # random square symmetry per sample, heading channels permuted
  limit_train: null       # cap on samples (null = all)
  limit_val: null
  # Per-epoch validation (early stopping, best.ckpt) on this many pairs spread evenly over the
  # validation split (null = all of it); metrics.json always sees the whole split. Shards run
  # terrain by terrain, so train.limit_val_batches reads the first terrains only.
  val_subset: null
  # Train on random train_crop² windows of each crop (null = whole crops). 160 costs a quarter
  # of the compute per sample: paper-scale data on a CPU (data.train_crop=160). Validation
  # and export always use the whole crop.
  train_crop: null
  # With train_crop: the last N of train.max_epochs train on whole crops, closing the
  # window-to-crop gap (FixRes) in the same run, at the cosine schedule's tail learning rate;
  # 0 = windows throughout. (train.init_from with whole crops is the two-run alternative.)
  full_crop_epochs: 0
  # With train.margin_weight > 0: a folder where the training labels' ACE decision margins are
  # computed once (resumable; paper scale: 9,500 crops, 9.6 min on 2 cores, 8.9 GB) and read
  # back every epoch; null = recompute them per sample, which nearly doubles a paper-scale CPU
  # step (2.4 s against 1.6 s with the cache). A folder outside data/dataset: not a DVC output.
  margin_cache: null

train:
  seed: 0
  max_epochs: 20
  lr: 1.0e-3
  # Cosine decay of lr: "epoch" steps it at each epoch's end (to 0 after max_epochs: a
  # 1-epoch run stays at lr throughout), "step" after every optimiser step, down to 0 at the
  # run's last: what a short warm restart (train.init_from) wants. The demo's runs use "epoch".
  lr_schedule: epoch
  # lr multipliers by the network's module name (its state_dict prefix), e.g. {footprint: 10}:
  # a part grown over a trained net by train.init_from starts at zero and has far to go,
  # the trained rest only a little. null = one lr for all.
  lr_scales: null
  weight_decay: 1.0e-4
  # Class-weighted BCE rather than focal loss: labels are exact (ACE is deterministic), so
  # there is no label noise for focal loss to discount, and the planner ranks paths by the
  # predicted probability (C_proxy), which focal loss miscalibrates. pos_weight "auto" sets
  # the fail class weight to n_pass / n_fail inside the footprint mask of the training data.
  loss: bce
  pos_weight: auto
  # Auxiliary regression of each label's ACE decision margin (mlnav/ace/margin.py) by a
  # training-only second head of the U-Net, weighted against the BCE (0 = off). Most wrong
  # cells of a trained net lie within a few percent of a limit (bench_heuristic_errors.py),
  # where the binary label says only which side a cell is on. Targets: margin / margin_scale,
  # clipped to ±1. Costs ACE with its bounds per training sample (~0.1 s per paper crop).
  margin_weight: 0.0
  margin_scale: 0.25
  # Train a U-Net for a pose refiner (pipelines.refine): the loss leaves out the poses whose
  # logit lies within this of the decision logit (the refiner decides those), so the net's
  # capacity goes to the poses it decides itself. A refined net's refine_tau; 0 = off. In a
  # matched one-epoch warm start at paper scale it moved no error into the band and refined
  # as its control did (README, session 19).
  defer_tau: 0.0
  patience: 6             # early stopping on val_loss
  accelerator: cpu        # gpu for paper scale: train.accelerator=gpu
  devices: 1
  # or bf16-mixed: bfloat16 autocast, fast only where the CPU has AMX or AVX-512 BF16 (lscpu
  # flags amx_bf16 / avx512_bf16): x1.78 on session 9's Intel CPU, but 7.9x *slower* than
  # float32 on session 15's AVX2-only AMD EPYC (bench_training.py); training warns there.
  precision: 32-true
  threads: 2              # torch intra-op threads on CPU
  # torch.compile the network (Inductor: fused C++ kernels for the forward and backward) for
  # training and the final validation. The weights, checkpoints and export are the same as
  # eager's (state_dict keys unchanged); compiling takes under a minute per input shape at
  # float32 (bench_training.py's warm-up: 45-57 s at paper scale).
  # For long runs (README: paper-scale step times with and without); false keeps the demo's
  # minutes free of compile time. Not part of the run's identity: a run resumes either way.
  compile: false
  deterministic: true
  # Exponential moving average of the weights, decay per optimiser step (null = none): the
  # average is what validation, best.ckpt / last.ckpt's state_dict and the export see; the raw
  # weights train on (and resume from the checkpoint's current_model_state). 0.999 remembers
  # ~1,000 steps: for long runs (paper scale: 594 steps per epoch), not the demo's 200 in all.
  ema_decay: null
  # Warm start: a checkpoint (best.ckpt / last.ckpt of an earlier run of the same model and
  # dataset geometry) whose weights start this run; optimiser and cosine schedule start afresh.
  init_from: null
  # Wall-clock cap "DD:HH:MM:SS" (null = none), checked after every step; not part of the run's
  # identity, so a run stopped by it resumes with a larger cap.
  max_time: null
  limit_train_batches: 1.0
  limit_val_batches: 1.0   # per-epoch validation only; metrics.json always sees the whole split
  log_every_n_steps: 5
  # out_dir holding another config's checkpoints: error, or restart (discard; dvc repro)
  on_config_change: error

out_dir: models/${model.name}
report_dir: reports

hydra:
  run:
    dir: outputs/train/${model.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/train_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${model.name}
  job:
    chdir: false
  callbacks:
    compare_models:
      _target_: mlnav.report.table2.CompareCallback
