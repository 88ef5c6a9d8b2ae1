# python -m pipelines.make_dataset [scale=test|demo|full|paper] [terrain=mixed|benign|complex] ...
defaults:
  - terrain: mixed
  - rover: perseverance
  - ace: default
  - perception: default
  - dataset: default
  - scale: demo
  - _self_

hydra:
  run:
    dir: outputs/make_dataset/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
