# python -m pipelines.train model=unet scale=demo
# python -m pipelines.train -m model=unet,segnet,deeplabv3plus,pspnet scale=demo  (comparison)
defaults:
  - model: unet
  - _self_
  - scale: demo     # after _self_: a scale overrides the train/data values below
  # A model's own recipe at a scale, where it has one (conf/recipe/<model>_<scale>.yaml:
  # the deployed U-Net's paper-scale training), after the scale: it overrides both.
  - optional recipe: ${model}_${scale}

data:
  dir: data/dataset       # made by pipelines.make_dataset
  batch_size: 8
  num_workers: 1          # HDF5 reading in worker processes, overlapping the training step
  augment: true           # random square symmetry per sample, heading channels permuted
  # Per-epoch validation (early stopping, best.ckpt) on this many pairs spread evenly over the
  # validation split (null = all of it); metrics.json always sees the whole split. Shards run
  # terrain by terrain, so train.limit_val_batches would read the first terrains only.
  val_subset: null
  # Train on random train_crop² windows of each crop (null = whole crops): a 160² window of a
  # 320² crop costs a quarter of the compute per sample. Validation and export always use
  # the whole crop.
  train_crop: null
  # With train_crop: the last N of train.max_epochs train on whole crops, closing the
  # window-to-crop gap (FixRes) in the same run, at the cosine schedule's tail learning rate;
  # 0 = windows throughout.
  full_crop_epochs: 0
  # With train_crop: the whole training crops (spread over the split) that BatchNorm's
  # statistics are re-estimated on before each validation, so validation and the export see
  # whole-crop statistics.
  bn_crops: 256

train:
  seed: 0
  max_epochs: 20
  lr: 1.0e-3              # AdamW; cosine decay stepped per epoch, to 0 after max_epochs
  weight_decay: 1.0e-4
  # Fail-class weight of the class-weighted BCE: "auto" = n_pass / n_fail inside the
  # footprint mask of the training data, so both classes weigh the same; the planner's
  # calibrated P(fail) removes the shift it gives the logits.
  pos_weight: auto
  patience: 6             # early stopping on val_loss
  accelerator: cpu        # gpu for a GPU run: train.accelerator=gpu
  devices: 1
  # 32-true, or bf16-mixed: bfloat16 autocast, fast only where the CPU has AMX or AVX-512 BF16
  # (lscpu flags amx_bf16 / avx512_bf16); training warns where it is emulated
  # (benchmarks/bench_training.py --precisions 32,bf16 measures both).
  precision: 32-true
  threads: 2              # torch intra-op threads on CPU
  # torch.compile the network (Inductor: fused kernels for the forward and backward) for
  # training and the final validation, one graph per input shape: worth its compile time in
  # long runs. The weights, checkpoints and export are eager's (state_dict keys unchanged);
  # not part of the run's identity, so a run resumes either way.
  compile: false
  deterministic: true
  # Exponential moving average of the weights, decay per optimiser step (null = none): the
  # average is what validation, best.ckpt / last.ckpt's state_dict and the export see; the raw
  # weights train on (and resume from the checkpoint's current_model_state). 0.999 remembers
  # ~1,000 steps: for long runs.
  ema_decay: null
  # Wall-clock cap "DD:HH:MM:SS" (null = none), checked after every step; not part of the run's
  # identity, so a run stopped by it resumes with a larger cap.
  max_time: null
  limit_train_batches: 1.0  # share (or number) of the training batches per epoch
  limit_val_batches: 1.0  # per-epoch validation only; metrics.json always sees the whole split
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
