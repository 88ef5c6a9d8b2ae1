# Parameters of the DVC pipeline (dvc.yaml); change them with `dvc exp run -S key=value`.
# Everything else is in the Hydra configs under conf/, which the stages list as deps.
scale: demo              # test | demo | paper (conf/scale/, conf/eval/)
workers: 2               # processes for the dataset and the Monte Carlo runs
models: [unet, segnet, deeplabv3plus, pspnet]   # trained and compared (paper Table II)
# Planner variants of Table I (conf/experiment/); the learned ones use the ONNX model.
variants_classic: [baseline, baseline_dagger, oracle_dagger, sobel_dagger, oracle_dagger_ff]
variants_learned: [mlnav, mlnav_dagger, mlnav_dagger_bt, mlnav_dagger_dt, mlnav_dagger_vlt,
                   mlnav_dagger_ff]   # _ff: fail-first ACE order, beyond the paper
# Table III's variants on the real-terrain suite (terrain=real), as Table I's lists.
variants_real_classic: [baseline, baseline_dagger, oracle_dagger]
variants_real_learned: [mlnav_dagger]
