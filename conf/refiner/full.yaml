# The deployed refiner at full scale: the paper scale's (conf/refiner/paper.yaml).
defaults:
  - paper
