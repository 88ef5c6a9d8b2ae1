# Monte Carlo evaluation (mlnav/sim/montecarlo.py; paper Table I) with statistical power:
# 30 test terrains per class (60 drives per variant), on any scale's models:
#   python -m pipelines.evaluate experiment=mlnav_dagger eval=full [runner=ray runner.address=auto]
# About 15-30 min per variant on 2 cores with the local runner. Every variant run with this
# section drives the same terrains and start/goal pairs, so the report pairs them trial by
# trial (the paired ratios' bootstrap resamples terrains).
name: ${experiment_name}          # results go to out_dir; sweeps set a distinct name
seed: 900001                      # test terrains: seeds from here, checked against training
n_terrains: 30                    # per preset of terrain=suite (DEM: 1)
terrain_size_m: 70.0              # synthetic test terrains (m); room for the drive + 10 m range
pairs_per_terrain: 1
real_pairs_per_window: null       # terrain=real: every start/goal pair of each window (null)
pairs: null                       # explicit [[sx, sy, spsi, gx, gy], ...] instead of sampling
min_distance_m: 30.0              # start-goal distance drawn in [min, max]
max_distance_m: 60.0
edge_margin_m: 6.0                # start and goal this far inside the terrain
# An ad-hoc run writes here, apart from the pipeline's reports/eval/<variant>.
out_dir: outputs/eval/${scale_name}/${terrain.name}/full/${eval.name}
dataset_dir: data/dataset         # the training dataset (its index.json seeds are checked)
progress: true
on_config_change: error           # restart: discard trials of another config (dvc repro)
# terrain=real: a window whose file is absent is dropped and recorded in aggregate.json's
# skipped (dvc.yaml's evaluate_real on a machine without the shared DEM); false: an error.
skip_missing_terrain: false
