"""Generate one synthetic terrain and write a hillshade PNG plus its metadata (JSON).

python -m pipelines.preview_terrain terrain=complex seed=3
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from mlnav.cli import run_stage


def _preview(cfg: DictConfig) -> None:
    from pathlib import Path

    from mlnav.io import write_json_atomic
    from mlnav.report.pictures import plot_terrain
    from mlnav.terrain.synthetic import generate_terrain, spec_from_config

    terrain = generate_terrain(spec_from_config(cfg.terrain), int(cfg.seed))
    m = terrain.meta
    title = (
        f"{m.preset} seed {m.seed}: {m.terrain_class}, slope {m.slope_deg:.1f}° "
        f"(uphill {m.slope_azimuth_deg:.0f}°), k = {m.k:.3f}, {len(m.rocks)} rocks"
    )
    png = plot_terrain(terrain.grid, title, cfg.out)
    meta = Path(cfg.out).with_suffix(".json")
    write_json_atomic(meta, m.summary())
    print(f"{title}\n  picture: {png}\n  metadata: {meta}")


@hydra.main(config_path="../conf", config_name="preview_terrain", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_stage(lambda: _preview(cfg))


if __name__ == "__main__":
    main()
