# python -m pipelines.compare  (also run automatically at the end of a training multirun)
models_dir: models        # holds <name>/metrics.json and best.ckpt per trained model
dataset_dir: data/dataset
report_dir: reports

hydra:
  run:
    dir: outputs/compare/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
