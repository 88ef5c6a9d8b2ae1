# python -m pipelines.preview_terrain terrain=complex seed=3 [out=reports/terrain.png]
defaults:
  - terrain: mixed
  - _self_

seed: 0
out: reports/terrain_${terrain.name}_${seed}.png

hydra:
  run:
    dir: outputs/preview_terrain/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
