"""ACE checks per planning cycle under each order of the checks inside a path: driving order
(ENav's), fail-first by the predicted failure p, and fail-first by p·m (the search's
``pose_order=risk``: p times the number m of tree paths through the pose).

    python benchmarks/bench_pose_order.py [--json reports/bench_pose_order.json]
        [--experiment mlnav_dagger_ff] [--terrains 3] [override ...]

Drives ``--terrains`` trials per terrain class of the experiment's Monte Carlo (the overrides
are Hydra overrides of ``conf/evaluate.yaml``, e.g. ``scale=paper
heuristic.model_path=models/heuristic_paper.onnx eval.dataset_dir=data/dataset_paper``) and,
at every cycle, runs the search once per order on the same map and ranking. The experiment
must be a † variant (``min_ace_checks`` 0): then the chosen path does not depend on the order,
so one drive measures all three (checked at every cycle). Cycles are pooled per class, as
Table I pools them; "dead-end" cycles are those where no path passed.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402

ORDERS = ("driving", "p", "p*m")


@contextmanager
def every_order(counts: dict[str, list[int]], dead: list[bool]):
    """While active, each planning cycle's search also runs under every order of ORDERS;
    the planner keeps the driving-order result (the same chosen path, checked)."""
    import numpy as np

    import mlnav.planner.planner as planner_module
    from mlnav.planner.enav import SearchParams, enav_search

    def search(order, ppi, n_poses, c_goal, check, n_unique, params, pose_risk=None):
        if pose_risk is None:
            raise SystemExit(
                "the planner passed no risk: use a † experiment with search.pose_order=risk "
                "and a heuristic (e.g. --experiment mlnav_dagger_ff)"
            )
        # The search keys fail-first by risk·m; passing p / m makes that key p alone.
        m = np.bincount(ppi[ppi >= 0], minlength=n_unique).astype(np.float64)
        risks = {"driving": None, "p": np.asarray(pose_risk) / np.maximum(m, 1), "p*m": pose_risk}
        out = {}
        for name, risk in risks.items():
            p = SearchParams(
                params.min_ace_checks,
                params.budget_checks,
                "driving" if risk is None else "risk",
            )
            out[name] = enav_search(order, ppi, n_poses, c_goal, check, n_unique, p, risk)
            counts[name].append(out[name].ace_checks)
        if len({r.chosen for r in out.values()}) != 1:
            raise AssertionError(f"the orders chose different paths: {out}")
        dead.append(out["driving"].chosen is None)
        return out["driving"]

    saved = planner_module.enav_search
    planner_module.enav_search = search
    try:
        yield
    finally:
        planner_module.enav_search = saved


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--experiment", default="mlnav_dagger_ff")
    ap.add_argument("--terrains", type=int, default=3, help="trials per terrain class")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of conf/evaluate.yaml")
    args = ap.parse_args()

    import numpy as np

    from mlnav.report.examples import compose_eval_config, rerun_trial
    from mlnav.sim.montecarlo import plan_trials

    cfg = compose_eval_config(args.experiment, args.overrides)
    if cfg["search"]["min_ace_checks"] != 0 or cfg["search"]["pose_order"] != "risk":
        raise SystemExit(
            f"{args.experiment} has min_ace_checks {cfg['search']['min_ace_checks']} and "
            f"pose_order {cfg['search']['pose_order']}: use a † fail-first experiment "
            "(min_ace_checks 0, pose_order risk), e.g. mlnav_dagger_ff or oracle_dagger_ff"
        )
    per_class: dict[str, dict[str, list]] = {}
    taken: dict[str, int] = {}
    for spec in plan_trials(cfg):
        cls = spec.terrain_name
        if taken.get(cls, 0) >= args.terrains:
            continue
        taken[cls] = taken.get(cls, 0) + 1
        acc = per_class.setdefault(cls, {"dead": [], **{o: [] for o in ORDERS}})
        counts = {o: [] for o in ORDERS}
        dead: list[bool] = []
        with every_order(counts, dead):
            trial, _, _ = rerun_trial(cfg, spec)
        for o in ORDERS:
            acc[o] += counts[o]
        acc["dead"] += dead
        print(
            f"{spec.trial_id}: {trial.outcome}, {len(dead)} cycles, checks/cycle "
            + ", ".join(f"{o} {np.mean(counts[o]):.1f}" for o in ORDERS),
            flush=True,
        )
    rows, figures = [], {"experiment": args.experiment, "overrides": args.overrides}
    for cls, acc in per_class.items():
        dead = np.array(acc["dead"], bool)
        for part, mask in (("all", np.ones_like(dead)), ("dead-end", dead), ("moving", ~dead)):
            if not mask.any():
                continue
            means = {o: float(np.mean(np.array(acc[o])[mask])) for o in ORDERS}
            rows.append(
                [cls, part, int(mask.sum())]
                + [means[o] for o in ORDERS]
                + [f"{means['p*m'] / means['driving']:.3f}"]
            )
            for o in ORDERS:
                figures[f"{cls}_{part}_{o}_checks_per_cycle"] = means[o]
    print_table(
        f"ACE checks per cycle by pose order, {args.experiment} "
        f"({args.terrains} trials per class; {' '.join(args.overrides) or 'no overrides'})",
        ["class", "cycles", "n", "driving", "p", "p*m", "p*m / driving"],
        rows,
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
