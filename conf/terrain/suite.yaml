# The Monte Carlo test suite (pipelines.evaluate, paper Table I): test terrains drawn from each
# of these presets (conf/terrain/<name>.yaml), eval.n_terrains of each, eval.terrain_size_m
# across. The map resolution is the scale's (terrain.resolution, conf/scale/); seeds come from
# eval.seed.
name: suite
presets: [benign, complex]
