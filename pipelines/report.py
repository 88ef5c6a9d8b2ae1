"""The evaluation report: headline, targets, Table I of every evaluated variant, Table II,
Table III (real terrain), pictures; with publish=true also the generated blocks of README.md
and docs/.

python -m pipelines.report [eval_dir=reports/eval] ['eval_overrides=["scale=test"]'] [publish=true]
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from mlnav.cli import run_stage


def _report(cfg: DictConfig) -> None:
    from pathlib import Path

    import cv2

    from mlnav.report.build import build_report

    cv2.setNumThreads(int(cfg.threads))
    r = build_report(
        cfg.eval_dir,
        cfg.models_md,
        cfg.out_dir,
        real_eval_dir=cfg.real_eval_dir,
        drive_examples=bool(cfg.drive_examples),
        eval_overrides=[str(o) for o in cfg.eval_overrides],
        drive_variant=cfg.drive_variant,
        dataset_dir=cfg.dataset_dir,
        publish_to=[str(d) for d in cfg.documents] if cfg.publish else [],
        drive_picture=cfg.drive_picture,
    )
    for t in r.targets:
        print(f"  {t.status:5s} {t.name} [{t.terrain_class}]: {t.measured} (goal {t.goal})")
    for doc, names in r.published.items():
        if not Path(doc).is_file():
            print(f"{doc}: not found, nothing published")
        else:
            print(f"{doc}: {', '.join(names) or 'no generated block'} published")
    print(f"written: {r.markdown}, {len(r.figures)} figures")
    print(f"report: {r.html}")


@hydra.main(config_path="../conf", config_name="report", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_stage(lambda: _report(cfg))


if __name__ == "__main__":
    main()
