# Monte Carlo evaluation (mlnav/sim/montecarlo.py; paper Table I), demo scale: minutes on
# 2 cores per variant. Every variant run with the same section drives the same terrains and
# start/goal pairs.
name: ${experiment_name}          # results go to out_dir; sweeps set a distinct name
seed: 900001                      # test terrains: seeds from here, checked against training
n_terrains: 8                     # per preset of terrain=suite (DEM: 1): 16 drives per variant
terrain_size_m: 60.0              # synthetic test terrains (m); room for the drive + 10 m range
pairs_per_terrain: 1
real_pairs_per_window: 3          # terrain=real: the first 3 start/goal pairs of each window
pairs: null                       # explicit [[sx, sy, spsi, gx, gy], ...] instead of sampling
min_distance_m: 25.0              # start-goal distance drawn in [min, max]
max_distance_m: 50.0
edge_margin_m: 6.0                # start and goal this far inside the terrain
# An ad-hoc run (a DEM, a sweep) writes here, apart from the pipeline's reports/eval/<variant>
# (dvc.yaml passes eval.out_dir), so it never touches the pipeline's trials.
out_dir: outputs/eval/${scale_name}/${terrain.name}/${eval.name}
dataset_dir: data/dataset         # the training dataset (its index.json seeds are checked)
progress: true
on_config_change: error           # restart: discard trials of another config (dvc repro)
# terrain=real: a window whose file is absent is dropped and recorded in aggregate.json's
# skipped (dvc.yaml's evaluate_real on a machine without the shared DEM); false: an error.
skip_missing_terrain: false
