"""Paper Table II, the trained heuristics compared: reports/models.{md,csv}, curves and
predictions.

python -m pipelines.compare [models_dir=models] [dataset_dir=data/dataset]
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from mlnav.cli import run_stage


@hydra.main(config_path="../conf", config_name="compare", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from mlnav.report.table2 import compare_models

    md = run_stage(lambda: compare_models(cfg.models_dir, cfg.dataset_dir, cfg.report_dir))
    print(md.read_text())
    print(
        f"written: {md}, {md.with_suffix('.csv')}, {md.parent / 'model_curves.png'}, "
        f"{md.parent / 'model_predictions.png'}"
    )


if __name__ == "__main__":
    main()
