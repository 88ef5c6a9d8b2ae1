# Parameters of the DVC pipeline (dvc.yaml); change them with `dvc exp run -S key=value`, or
# for a long run that must resume, `python -m pipelines.set_params key=value` then `dvc repro`.
# Everything else is in the Hydra configs under conf/, which the stages list as deps.
scale: demo              # test | demo | full | paper (conf/scale/, conf/eval/)
workers: 2               # processes for the dataset and the Monte Carlo runs
models: [unet, segnet, deeplabv3plus, pspnet]   # trained and compared (paper Table II)
# Planner variants of Table I (conf/experiment/); the learned ones use the ONNX model. The
# demo drives the four its targets compare; `make full` (docs/reproduction.md) sets every
# variant of Table I and Table III (the Makefile's FULL_PARAMS).
variants_classic: [baseline, baseline_dagger, oracle_dagger]
variants_learned: [mlnav_dagger]
# Table III's variants on the real-terrain suite (terrain=real), as Table I's lists.
variants_real_classic: [baseline]
variants_real_learned: [mlnav_dagger]
