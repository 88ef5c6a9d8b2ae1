"""Generate the 8-heading ACE-map dataset (HDF5 shards + index.json).

python -m pipelines.make_dataset scale=demo
python -m pipelines.make_dataset scale=paper dataset.workers=16 dataset.out_dir=/big/disk
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from mlnav.cli import run_stage


@hydra.main(config_path="../conf", config_name="make_dataset", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from mlnav.data.generate import make_dataset

    index = run_stage(lambda: make_dataset(cfg), resumable=True)
    print(
        f"{index['n_pairs']} pairs in {cfg.dataset.out_dir} "
        f"({index['pairs_generated_this_run']} generated in "
        f"{index['generation_seconds_this_run']:.1f} s this run); summary: "
        f"python -m mlnav.report.dataset {cfg.dataset.out_dir} --png reports/dataset_samples.png"
    )


if __name__ == "__main__":
    main()
