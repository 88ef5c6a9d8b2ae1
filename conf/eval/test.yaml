# Monte Carlo evaluation at test scale (tests, CI): seconds, a 0.1 m map and short drives.
name: ${experiment_name}
seed: 900001
n_terrains: 1
terrain_size_m: 26.0              # synthetic test terrains (m); room for the drive + 10 m range
pairs_per_terrain: 2
real_pairs_per_window: null       # terrain=real: every start/goal pair of each window (null)
pairs: null
min_distance_m: 8.0
max_distance_m: 11.0
edge_margin_m: 5.0
# An ad-hoc run (a DEM, a sweep) writes here, apart from the pipeline's reports/eval/<variant>
# (dvc.yaml passes eval.out_dir), so it never touches the pipeline's trials.
out_dir: outputs/eval/${scale_name}/${terrain.name}/${eval.name}
dataset_dir: data/dataset
progress: true
on_config_change: error           # restart: discard trials of another config (dvc repro)
# terrain=real: a window whose file is absent is dropped and recorded in aggregate.json's
# skipped (dvc.yaml's evaluate_real on a machine without the shared DEM); false: an error.
skip_missing_terrain: false
