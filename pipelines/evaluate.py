"""Monte Carlo evaluation of one planner variant (paper Table I).

python -m pipelines.evaluate experiment=mlnav_dagger [scale=demo] [runner=ray]
python -m pipelines.evaluate -m experiment=baseline,mlnav,baseline_dagger,mlnav_dagger
python -m pipelines.evaluate terrain=dem terrain.path=/abs/dem.npy terrain.resolution=1.0
python -m pipelines.evaluate terrain=real experiment=mlnav_dagger
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from mlnav.cli import run_stage


def _evaluate(cfg: DictConfig) -> None:
    from mlnav.sim.montecarlo import evaluate

    s = evaluate(cfg)
    print(
        f"{cfg.eval.name}: {s.n_trials} trials ({s.n_run} run now, {s.wall_s:.0f} s) -> "
        f"{s.out_dir}/trials.csv, aggregate.json"
    )
    for record in s.aggregate.get("skipped", []):
        print(f"  {record['terrain_class']:17s} {record['reason']}")
    for cls, m in s.aggregate["by_class"].items():
        print(
            f"  {cls:17s} success {m['success_rate_pct']:5.1f} %  ACE checks/cycle "
            f"{m['ace_checks_per_cycle']:6.1f}  overthink {m['overthink_rate_pct']:5.1f} %  "
            f"inefficiency {m['path_inefficiency_pct']:5.1f} %  "
            f"safety violations {m['safety_violations']}"
        )


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_stage(lambda: _evaluate(cfg), resumable=True)


if __name__ == "__main__":
    main()
