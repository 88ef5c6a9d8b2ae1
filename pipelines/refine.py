"""Fit a per-pose refiner of a trained U-Net's uncertain poses (``conf/refine.yaml``, the
refiner's settings per scale in ``conf/refiner/``).

python -m pipelines.refine checkpoint=models/unet/best.ckpt out_dir=models/unet_refined \
    dataset_dir=data/dataset [scale=paper] [refiner.fraction=0.1 refiner.hidden=16 ...]

Exit status 2 (message only) for a missing checkpoint, one that is not a plain U-Net, or a
dataset other than the network's own.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig, OmegaConf

from mlnav.cli import run_stage


def _refine(cfg: DictConfig):
    from mlnav.models.refine import refine

    for key in ("checkpoint", "out_dir"):
        if OmegaConf.is_missing(cfg, key) or cfg[key] in (None, ""):
            raise ValueError(
                f"give {key}=PATH (python -m pipelines.refine checkpoint=... out_dir=...)"
            )
    return refine(cfg)


@hydra.main(config_path="../conf", config_name="refine", version_base="1.3")
def main(cfg: DictConfig) -> None:
    m = run_stage(lambda: _refine(cfg))
    print(
        f"refined U-Net → {m['best_checkpoint']}: "
        f"val pixel accuracy {100 * m['val_acc_pixel']:.2f} %, "
        f"balanced {100 * m['val_balanced_acc']:.2f} %, AUROC {m['val_auroc']:.4f}; "
        f"tau {m['refine_tau']:.3f} ({100 * m['refine_fraction']:.0f} % of the poses), "
        f"{m['refine_fit_poses']:,} fitted poses ({100 * m['refine_fit_acc']:.2f} % right)"
    )


if __name__ == "__main__":
    main()
