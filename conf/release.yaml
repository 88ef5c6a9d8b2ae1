# python -m pipelines.release [scale=<the run's scale>] [out_dir=pretrained]
# Ships a finished pipeline run's deployed heuristic: copies models/heuristic.onnx into
# out_dir with its model card (README.md) and metrics.json (mlnav/report/model_card.py).
# Run it after the finished `dvc repro` of the scale you ship (`make full`: make release).
defaults:
  - scale: demo          # the run's scale: its deploy_model says which Table II row it is
  - _self_

onnx: models/heuristic.onnx
models_csv: reports/models.csv          # Table II (the compare stage)
eval_dirs: [reports/eval, reports/eval_real]   # Table I and the real-terrain suite, if run
dataset_index: data/dataset/index.json
out_dir: pretrained
command: make demo                      # the command that made the run, for the card
max_mb: 5.0

hydra:
  run:
    dir: outputs/release/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
