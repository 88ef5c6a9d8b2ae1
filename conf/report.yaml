# python -m pipelines.report [eval_dir=reports/eval] ['eval_overrides=["scale=test"]']
# Gathers every <eval_dir>/<variant>/aggregate.json into Table I, adds Table II (models_md),
# Table III (<real_eval_dir>/<variant>/aggregate.json, the real-terrain suite),
# bar plots and example drives: <out_dir>/results.md (figures/ beside it), index.html and the
# generated blocks <out_dir>/blocks/<name>.md. publish=true also rewrites those blocks in the
# documents below (dvc.yaml's report stage does), so they show the last run's figures.
eval_dir: reports/eval
real_eval_dir: reports/eval_real  # Table III's runs on terrain=real; absent: the report says so
models_md: reports/models.md
dataset_dir: data/dataset # its index.json gives the dataset stage's run time
out_dir: reports
drive_examples: true      # re-drive the best, worst and a failed trial of one variant
drive_variant: null       # null: mlnav_dagger if evaluated, else the first variant
eval_overrides: []        # the evaluations' overrides beyond experiment= (e.g. ["scale=test"])
publish: false            # true: publish the generated blocks into `documents`
documents: [README.md, docs/evaluation.md, docs/models.md]  # a missing one is skipped
drive_picture: docs/images/drive.png  # the first example drive is copied here when publishing
threads: 1                # OpenCV threads while re-driving

hydra:
  run:
    dir: outputs/report/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
