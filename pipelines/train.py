"""Train a heuristic architecture on the ACE-map dataset.

python -m pipelines.train model=unet scale=demo
python -m pipelines.train -m model=unet,segnet,deeplabv3plus,pspnet scale=demo
    (multirun: trains all four on the same data, then writes reports/models.{md,csv})
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from mlnav.cli import run_stage


@hydra.main(config_path="../conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from mlnav.models.train import train

    m = run_stage(lambda: train(cfg))
    print(
        f"{m['model']}: val pixel accuracy {m['val_acc_pixel']:.4f}, balanced "
        f"{m['val_balanced_acc']:.4f}, AUROC {m['val_auroc']:.4f}; train accuracy "
        f"{m['train_acc']:.4f}; {m['params']:,} parameters, {m['train_seconds']:.0f} s; "
        f"checkpoint {m['best_checkpoint']}"
    )


if __name__ == "__main__":
    main()
