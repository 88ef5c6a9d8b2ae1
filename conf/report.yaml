# python -m pipelines.report [eval_dir=reports/eval] ['eval_overrides=["scale=test"]']
# Gathers every <eval_dir>/<variant>/aggregate.json into Table I, adds Table II (models_md),
# bar plots and example drives: <out_dir>/results.md (figures/ beside it) and index.html.
eval_dir: reports/eval
models_md: reports/models.md
out_dir: reports
drive_examples: true      # re-drive the best, worst and a failed trial of one variant
drive_variant: null       # null: mlnav_dagger if evaluated, else the first variant
eval_overrides: []        # the evaluations' overrides beyond experiment= (e.g. ["scale=test"])
threads: 1                # OpenCV threads while re-driving

hydra:
  run:
    dir: outputs/report/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
