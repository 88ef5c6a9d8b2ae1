"""Ship a finished pipeline run's heuristic: ``pretrained/`` gets the deployed ONNX file, its
model card and its metrics (:mod:`mlnav.report.model_card`).

python -m pipelines.release [scale=demo] ['command="make full"'] [out_dir=...]

Exit status 2 (message only) for a missing run output, a file over ``max_mb`` or one the
planner would refuse (another ACE version, map conventions).
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from mlnav.cli import run_stage


def _release(cfg: DictConfig) -> None:
    from mlnav.report.model_card import release

    info = release(
        cfg.onnx,
        cfg.models_csv,
        [str(d) for d in cfg.eval_dirs],
        cfg.out_dir,
        recipe=str(cfg.command),
        scale=str(cfg.scale_name),
        dataset_index=cfg.dataset_index,
        refined=str(cfg.deploy_model) == "unet_refined",
        max_mb=float(cfg.max_mb),
    )
    print(
        f"{cfg.out_dir}/: {info['file']} ({info['size_mb']:.2f} MB, {info['metadata']['model']}, "
        f"code {info['metadata']['code_version'][:12]}, ACE version "
        f"{info['metadata']['ace_version']}), README.md, metrics.json; closed loop on "
        f"{', '.join(info['closed_loop']) or 'no evaluation'}"
    )


@hydra.main(config_path="../conf", config_name="release", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_stage(lambda: _release(cfg))


if __name__ == "__main__":
    main()
