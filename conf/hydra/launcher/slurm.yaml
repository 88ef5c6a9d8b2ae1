# SLURM multiruns through Hydra's submitit launcher (pip install -e '.[slurm]'): each job of a
# multirun becomes one SLURM job, e.g. every Table I variant at paper scale, one node each:
#   python -m pipelines.evaluate -m hydra/launcher=slurm scale=paper runner.workers=32 \
#       'eval.out_dir=reports/eval/${experiment_name}' \
#       experiment=baseline,baseline_dagger,oracle_dagger,sobel_dagger,oracle_dagger_ff,mlnav,mlnav_dagger,mlnav_dagger_bt,mlnav_dagger_dt,mlnav_dagger_vlt,mlnav_dagger_ff
# Results land in each variant's eval.out_dir as in a local run (resumable: resubmit to finish).
defaults:
  - submitit_slurm

partition: null          # your cluster's partition (hydra.launcher.partition=cpu)
timeout_min: 240         # minutes per job; size it with benchmarks/bench_montecarlo.py (trials per minute per core)
cpus_per_task: 32        # = runner.workers: one trial process per core
mem_gb: 64
nodes: 1
tasks_per_node: 1
gpus_per_node: 0         # evaluation is CPU work; train on a GPU node with train.accelerator=gpu
name: mlnav-${hydra.job.name}
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
