# python -m pipelines.export [scale=demo|full|paper] [checkpoint=PATH] [out=PATH]
#   [exporter=auto|dynamo|legacy] [dataset_dir=data/dataset]   (also checks parity on its crops)
# Checkpoint → ONNX for the planner (mlnav.planner.heuristic_onnx.OnnxHeuristic); the file is
# written only if ONNX Runtime's logits match torch's within parity_tol.
defaults:
  - scale: demo          # names the deployed model: deploy_model (conf/scale/<scale>.yaml)
  - _self_

# a .ckpt written by pipelines.train or pipelines.refine; by default the scale's deployed model
checkpoint: models/${deploy_model}/best.ckpt
out: models/heuristic.onnx
exporter: auto           # auto: dynamo, falling back to legacy (mlnav.models.export.AUTO_ORDER)
opset: 18                # ≥ 17; 18 is the dynamo exporter's own
dataset_dir: null        # dataset root (holds val/shard-*.h5); null: random crops only
n_random: 4              # random crops for the parity check
n_dataset: 8             # validation crops for the parity check (first shard)
parity_tol: 1.0e-4       # max |logit difference| torch vs onnxruntime
threads: 1               # ONNX Runtime threads for the parity check, as the planner runs it
seed: 0

hydra:
  run:
    dir: outputs/export/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
