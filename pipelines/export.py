"""Export a trained heuristic checkpoint to ONNX for the planner, parity-checked.

python -m pipelines.export [scale=demo|paper]   (the scale's deploy_model → models/heuristic.onnx)
python -m pipelines.export checkpoint=models/unet/best.ckpt out=models/heuristic_unet.onnx
python -m pipelines.export checkpoint=... out=... exporter=legacy dataset_dir=data/dataset

Exit status 2 (message only) for a missing or unusable checkpoint, or when ONNX Runtime's
logits differ from torch's by more than ``parity_tol``.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig, OmegaConf

from mlnav.cli import run_stage
from mlnav.heuristic_contract import N_INPUT_CHANNELS


def _export(cfg: DictConfig):
    from mlnav.models.export import export_checkpoint

    for key in ("checkpoint", "out"):
        if OmegaConf.is_missing(cfg, key) or cfg[key] in (None, ""):
            raise ValueError(f"give {key}=PATH (python -m pipelines.export checkpoint=... out=...)")
    return export_checkpoint(
        cfg.checkpoint,
        cfg.out,
        exporter=str(cfg.exporter),
        opset=int(cfg.opset),
        dataset_dir=cfg.dataset_dir,
        n_random=int(cfg.n_random),
        n_dataset=int(cfg.n_dataset),
        tol=float(cfg.parity_tol),
        threads=int(cfg.threads),
        seed=int(cfg.seed),
    )


def _summary(r, tol: float) -> str:
    m = r.metadata
    parity = f"{r.parity_random:.2e} on {r.n_random} random crops"
    if r.parity_dataset is not None:
        parity += f", {r.parity_dataset:.2e} on {r.n_dataset} validation crops"
    return (
        f"{m.model} → {r.path} ({r.size_mb:.2f} MB, {r.exporter} exporter)\n"
        f"  input (1, {N_INPUT_CHANNELS}, {m.crop_size}, {m.crop_size}) at {m.resolution} m/cell; "
        f"dataset {m.dataset_hash or '?'}; code {m.code_version}\n"
        f"  parity max |Δ logit| {parity} (tolerance {tol:g})"
    )


@hydra.main(config_path="../conf", config_name="export", version_base="1.3")
def main(cfg: DictConfig) -> None:
    report = run_stage(lambda: _export(cfg))
    print(_summary(report, float(cfg.parity_tol)))


if __name__ == "__main__":
    main()
