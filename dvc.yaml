# The MLNav pipeline: dataset -> train (each model) -> compare -> export -> evaluate (each
# variant; Table III's on real terrain) -> report. `dvc repro` runs what is out of date;
# `make demo` runs it at demo scale.
# Stages list their script, the code and config files they read (deps), the params.yaml keys
# they use (params) and their outputs. Long stages keep their outputs between attempts
# (persist) and resume; `on_config_change=restart` discards work of an older config or code.
# Run with the venv first on PATH (make demo does): stages call `python -m pipelines.<stage>`.
# Training curves of every model on one chart: `dvc plots show`.
plots:
  - validation pixel accuracy:
      x: epoch
      y:
        models/unet/curves.csv: val_acc_pixel
        models/segnet/curves.csv: val_acc_pixel
        models/deeplabv3plus/curves.csv: val_acc_pixel
        models/pspnet/curves.csv: val_acc_pixel

stages:
  dataset:
    cmd: >-
      python -m pipelines.make_dataset scale=${scale} dataset.workers=${workers}
      dataset.out_dir=data/dataset dataset.on_config_change=restart
      && python -m mlnav.report.dataset data/dataset --png reports/dataset_samples.png
    deps:
      - pipelines/make_dataset.py
      - mlnav/cli.py
      - mlnav/config.py
      - mlnav/report/pictures.py
      - mlnav/data/generate.py
      - mlnav/data/schema.py
      - mlnav/report/dataset.py
      - mlnav/terrain
      - mlnav/ace
      - mlnav/perception
      - mlnav/grid.py
      - mlnav/runs.py
      - mlnav/io.py
      - mlnav/workers.py
      - conf/make_dataset.yaml
      - conf/dataset
      - conf/terrain/mixed.yaml
      - conf/rover
      - conf/ace
      - conf/perception
      - conf/scale/${scale}.yaml
    params:
      - scale
      - workers
    outs:
      - data/dataset:
          persist: true
      - reports/dataset_samples.png:
          cache: false

  train:
    foreach: ${models}
    do:
      cmd: >-
        python -m pipelines.train model=${item} scale=${scale} out_dir=models/${item}
        train.on_config_change=restart
      deps:
        - data/dataset
        - pipelines/train.py
        - mlnav/cli.py
        - mlnav/config.py
        - mlnav/ace
        - mlnav/data/schema.py
        - mlnav/grid.py
        - mlnav/hardware.py
        - mlnav/heuristic_contract.py
        - mlnav/io.py
        - mlnav/runs.py
        - mlnav/models
        - mlnav/data/datamodule.py
        - mlnav/data/augment.py
        - conf/train.yaml
        - conf/model/${item}.yaml
        - conf/scale/${scale}.yaml
        - conf/recipe
      params:
        - scale
      outs:
        - models/${item}/best.ckpt:
            persist: true
        - models/${item}/last.ckpt:
            persist: true
        - models/${item}/logs:
            persist: true
      metrics:
        - models/${item}/metrics.json:
            cache: false
      plots:
        - models/${item}/curves.csv:
            cache: false
            x: epoch
            y: val_acc_pixel

  # The trained U-Net with a pose refiner (conf/refiner/<scale>.yaml): ACE's own first-stage
  # values at the exact wheel and belly offsets, through a per-pose MLP, on the poses the U-Net
  # is least sure of. Table II's "U-Net + refiner" row; the full and paper scales deploy it.
  refine:
    cmd: >-
      python -m pipelines.refine scale=${scale} checkpoint=models/unet/best.ckpt
      out_dir=models/unet_refined dataset_dir=data/dataset
    deps:
      - models/unet/best.ckpt
      - data/dataset
      - pipelines/refine.py
      - mlnav/cli.py
      - mlnav/config.py
      - mlnav/ace
      - mlnav/data/schema.py
      - mlnav/data/augment.py
      - mlnav/grid.py
      - mlnav/hardware.py
      - mlnav/heuristic_contract.py
      - mlnav/io.py
      - mlnav/runs.py
      - mlnav/models
      - mlnav/data/datamodule.py
      - conf/refine.yaml
      - conf/refiner
      - conf/scale/${scale}.yaml
    params:
      - scale
    outs:
      - models/unet_refined/best.ckpt
    metrics:
      - models/unet_refined/metrics.json:
          cache: false

  compare:
    cmd: python -m pipelines.compare models_dir=models dataset_dir=data/dataset report_dir=reports
    deps:
      - pipelines/compare.py
      - mlnav/cli.py
      - mlnav/config.py
      - mlnav/ace
      - mlnav/data/datamodule.py
      - mlnav/data/augment.py
      - mlnav/data/schema.py
      - mlnav/models
      - mlnav/grid.py
      - mlnav/hardware.py
      - mlnav/heuristic_contract.py
      - mlnav/io.py
      - mlnav/runs.py
      - mlnav/planner/heuristic_onnx.py
      - mlnav/report/document.py
      - mlnav/terrain
      - mlnav/report/table2.py
      - mlnav/report/pictures.py
      - conf/compare.yaml
      - data/dataset
      - models/unet/best.ckpt
      - models/unet_refined/best.ckpt
      - models/segnet/best.ckpt
      - models/deeplabv3plus/best.ckpt
      - models/pspnet/best.ckpt
    params:
      - models
    outs:
      - reports/models.md:
          cache: false
      - reports/models.csv:
          cache: false
      - reports/model_curves.png:
          cache: false
      - reports/model_predictions.png:
          cache: false

  # The scale's deployed model (conf/scale/<scale>.yaml: deploy_model) → ONNX for the planner:
  # the plain U-Net at test and demo scale, the refined one at full and paper scale. Both checkpoints
  # are deps: DVC reads params.yaml, not the scale's Hydra config.
  export:
    cmd: >-
      python -m pipelines.export scale=${scale} out=models/heuristic.onnx
      dataset_dir=data/dataset
    deps:
      - pipelines/export.py
      - mlnav/cli.py
      - mlnav/config.py
      - mlnav/ace
      - mlnav/terrain
      - mlnav/grid.py
      - mlnav/heuristic_contract.py
      - mlnav/io.py
      - mlnav/runs.py
      - mlnav/models
      - mlnav/planner/heuristic_onnx.py
      - conf/export.yaml
      - conf/scale/${scale}.yaml
      - data/dataset
      - models/unet/best.ckpt
      - models/unet_refined/best.ckpt
    params:
      - scale
    outs:
      - models/heuristic.onnx

  evaluate_classic:
    foreach: ${variants_classic}
    do:
      cmd: >-
        python -m pipelines.evaluate experiment=${item} scale=${scale} runner=local
        runner.workers=${workers} eval.out_dir=reports/eval/${item}
        eval.on_config_change=restart eval.progress=true
      deps:
        - pipelines/evaluate.py
        - mlnav/cli.py
        - mlnav/sim
        - mlnav/planner
        - mlnav/ace
        - mlnav/terrain
        - mlnav/perception
        - mlnav/grid.py
        - mlnav/config.py
        - mlnav/heuristic_contract.py
        - mlnav/runs.py
        - mlnav/io.py
        - mlnav/workers.py
        - conf/evaluate.yaml
        - conf/eval/${scale}.yaml
        - conf/scale/${scale}.yaml
        - conf/experiment/${item}.yaml
        - conf/planner
        - conf/tree
        - conf/heuristic
        - conf/runner
        - conf/rover
        - conf/ace
        - conf/perception
        - conf/sim
        - conf/terrain
        - conf/dataset
      params:
        - scale
        - workers
      outs:
        - reports/eval/${item}/trials:
            persist: true
        - reports/eval/${item}/trials.csv:
            cache: false
      metrics:
        - reports/eval/${item}/aggregate.json:
            cache: false

  # The learned variants read models/heuristic.onnx through heuristic.model_path=auto (the
  # default, as the report composes it), which picks this checkout's trained model.
  evaluate_learned:
    foreach: ${variants_learned}
    do:
      cmd: >-
        python -m pipelines.evaluate experiment=${item} scale=${scale} runner=local
        runner.workers=${workers} eval.out_dir=reports/eval/${item}
        eval.on_config_change=restart eval.progress=true
      deps:
        - models/heuristic.onnx
        - data/dataset/index.json
        - pipelines/evaluate.py
        - mlnav/cli.py
        - mlnav/sim
        - mlnav/planner
        - mlnav/ace
        - mlnav/terrain
        - mlnav/perception
        - mlnav/grid.py
        - mlnav/config.py
        - mlnav/heuristic_contract.py
        - mlnav/runs.py
        - mlnav/io.py
        - mlnav/workers.py
        - conf/evaluate.yaml
        - conf/eval/${scale}.yaml
        - conf/scale/${scale}.yaml
        - conf/experiment/${item}.yaml
        - conf/planner
        - conf/tree
        - conf/heuristic
        - conf/runner
        - conf/rover
        - conf/ace
        - conf/perception
        - conf/sim
        - conf/terrain
        - conf/dataset
      params:
        - scale
        - workers
      outs:
        - reports/eval/${item}/trials:
            persist: true
        - reports/eval/${item}/trials.csv:
            cache: false
      metrics:
        - reports/eval/${item}/aggregate.json:
            cache: false

  # Table III: the real-terrain suite (conf/terrain/real.yaml), windows of the shared Gale
  # DEM, held out from training and tuning. The DEM lies outside the repository
  # (../shared/data/mars_dem/), so it is not a dep: `dvc repro` fails on a stage whose dep is
  # missing ("No such file or directory"), and the pipeline must complete without it. Instead eval.skip_missing_terrain
  # records each window whose file is absent in aggregate.json's `skipped`, and the report
  # says Table III was not run and why. After the DEM appears (or changes), run
  # `dvc repro -s -f evaluate_real_classic evaluate_real_learned`, then `dvc repro`.
  evaluate_real_classic:
    foreach: ${variants_real_classic}
    do:
      cmd: >-
        python -m pipelines.evaluate terrain=real experiment=${item} scale=${scale}
        runner=local runner.workers=${workers} eval.out_dir=reports/eval_real/${item}
        eval.on_config_change=restart eval.progress=true eval.skip_missing_terrain=true
      deps:
        - pipelines/evaluate.py
        - mlnav/cli.py
        - mlnav/sim
        - mlnav/planner
        - mlnav/ace
        - mlnav/terrain
        - mlnav/perception
        - mlnav/grid.py
        - mlnav/config.py
        - mlnav/heuristic_contract.py
        - mlnav/runs.py
        - mlnav/io.py
        - mlnav/workers.py
        - conf/evaluate.yaml
        - conf/eval/${scale}.yaml
        - conf/scale/${scale}.yaml
        - conf/experiment/${item}.yaml
        - conf/planner
        - conf/tree
        - conf/heuristic
        - conf/runner
        - conf/rover
        - conf/ace
        - conf/perception
        - conf/sim
        - conf/terrain
        - conf/dataset
      params:
        - scale
        - workers
      outs:
        - reports/eval_real/${item}/trials:
            persist: true
        - reports/eval_real/${item}/trials.csv:
            cache: false
      metrics:
        - reports/eval_real/${item}/aggregate.json:
            cache: false

  evaluate_real_learned:
    foreach: ${variants_real_learned}
    do:
      cmd: >-
        python -m pipelines.evaluate terrain=real experiment=${item} scale=${scale}
        runner=local runner.workers=${workers} eval.out_dir=reports/eval_real/${item}
        eval.on_config_change=restart eval.progress=true eval.skip_missing_terrain=true
      deps:
        - models/heuristic.onnx
        - data/dataset/index.json
        - pipelines/evaluate.py
        - mlnav/cli.py
        - mlnav/sim
        - mlnav/planner
        - mlnav/ace
        - mlnav/terrain
        - mlnav/perception
        - mlnav/grid.py
        - mlnav/config.py
        - mlnav/heuristic_contract.py
        - mlnav/runs.py
        - mlnav/io.py
        - mlnav/workers.py
        - conf/evaluate.yaml
        - conf/eval/${scale}.yaml
        - conf/scale/${scale}.yaml
        - conf/experiment/${item}.yaml
        - conf/planner
        - conf/tree
        - conf/heuristic
        - conf/runner
        - conf/rover
        - conf/ace
        - conf/perception
        - conf/sim
        - conf/terrain
        - conf/dataset
      params:
        - scale
        - workers
      outs:
        - reports/eval_real/${item}/trials:
            persist: true
        - reports/eval_real/${item}/trials.csv:
            cache: false
      metrics:
        - reports/eval_real/${item}/aggregate.json:
            cache: false

  # Table I, the targets, Table II, Table III and pictures: reports/results.md, index.html, blocks/.
  # publish=true also rewrites the generated blocks of README.md and docs/*.md and the
  # README's picture (committed documents, not outputs: commit them after a run).
  report:
    cmd: >-
      python -m pipelines.report eval_dir=reports/eval real_eval_dir=reports/eval_real
      models_md=reports/models.md dataset_dir=data/dataset out_dir=reports 'eval_overrides=["scale=${scale}"]' publish=true
    deps:
      - pipelines/report.py
      - mlnav
      - conf/report.yaml
      # the evaluations' configs, which the report composes to re-drive its example drives
      - conf/evaluate.yaml
      - conf/eval/${scale}.yaml
      - conf/scale/${scale}.yaml
      - conf/experiment
      - conf/planner
      - conf/tree
      - conf/heuristic
      - conf/runner
      - conf/rover
      - conf/ace
      - conf/perception
      - conf/sim
      - conf/terrain
      - conf/dataset
      - reports/models.md
      - reports/models.csv
      - data/dataset/index.json
      - models/heuristic.onnx
      # every variant's folder (what the evaluate stages of params.yaml's lists write)
      - reports/eval
      - reports/eval_real
    params:
      - scale
    outs:
      - reports/index.html:
          cache: false
      - reports/results.md:
          cache: false
      - reports/figures:
          cache: false
      - reports/blocks:
          cache: false
