"""The evaluation report: Table I of every evaluated variant, targets, Table II, pictures.

python -m pipelines.report [eval_dir=reports/eval] ['eval_overrides=["scale=test"]']
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from mlnav.cli import run_stage


def _report(cfg: DictConfig) -> None:
    import cv2

    from mlnav.report.results import build_report

    cv2.setNumThreads(int(cfg.threads))
    r = build_report(
        cfg.eval_dir,
        cfg.models_md,
        cfg.out_dir,
        drive_examples=bool(cfg.drive_examples),
        eval_overrides=[str(o) for o in cfg.eval_overrides],
        drive_variant=cfg.drive_variant,
    )
    for t in r.targets:
        print(f"  {t.status:5s} {t.name} [{t.terrain_class}]: {t.measured} (goal {t.goal})")
    print(f"written: {r.markdown}, {len(r.figures)} figures")
    print(f"report: {r.html}")


@hydra.main(config_path="../conf", config_name="report", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_stage(lambda: _report(cfg))


if __name__ == "__main__":
    main()
