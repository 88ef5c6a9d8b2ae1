"""One closed-loop drive with pictures, on a synthetic terrain or a DEM.

python -m pipelines.drive experiment=mlnav terrain=complex seed=3 [video=true]
python -m pipelines.drive terrain=dem terrain.path=FILE 'terrain.crop=[x0,y0,w,h]' \
    terrain.rocks.k=0.05 [drive.start=[x,y,psi] drive.goal=[x,y]] experiment=baseline
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from mlnav.cli import run_stage


def _drive(cfg: DictConfig) -> None:
    import json
    import math
    from pathlib import Path

    import cv2

    from mlnav.report.drives import plot_drive, write_video
    from mlnav.sim.drive import drive_from_config

    cv2.setNumThreads(int(cfg.threads))
    trial, planner, truth, meta = drive_from_config(cfg)
    m = trial.metrics()
    name = f"{cfg.experiment_name}_{cfg.terrain.name}_{cfg.seed}"
    out = Path(cfg.out_dir)
    terrain = meta["terrain"]
    slope = f", slope {terrain['slope_deg']:.1f}°" if math.isfinite(terrain["slope_deg"]) else ""
    title = (
        f"{cfg.experiment_name} on {cfg.terrain.name} seed {cfg.seed} "
        f"({terrain['terrain_class']}{slope}, k = {terrain['k']:.3f}):\n{m['outcome']}, "
        f"{m['driven_m']:.1f} m driven of {m['straight_m']:.1f} m, "
        f"{m['ace_checks_per_cycle']:.0f} ACE checks/cycle"
    )
    png = plot_drive(trial, planner, truth, title, out / f"{name}.png")
    (out / f"{name}.json").write_text(json.dumps({**m, **meta}, indent=2, default=float))
    print(title.replace("\n", " "))
    if "model_path" in meta:
        print(f"heuristic: {meta['model_path']} (sha256 {meta['model_sha256'][:12]}…)")
    for k, v in m.items():
        print(f"  {k:28s} {v:.3f}" if isinstance(v, float) else f"  {k:28s} {v}")
    print(f"picture: {png}")
    if cfg.video:
        print(f"video: {write_video(trial, planner, truth, out / f'{name}.mp4')}")


@hydra.main(config_path="../conf", config_name="drive", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_stage(lambda: _drive(cfg))


if __name__ == "__main__":
    main()
