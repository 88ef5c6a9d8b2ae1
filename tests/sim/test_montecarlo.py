"""Monte Carlo runner: same trials for every variant, disjoint seeds, resume, backends agree."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mlnav.sim.metrics import aggregate, wilson_interval
from mlnav.sim.montecarlo import (
    TIMING_FIELDS,
    check_disjoint_from_training,
    evaluate,
    plan_trials,
    read_trials_csv,
)
from mlnav.sim.runners import LocalRunner, RayRunner, make_runner

ROOT = Path(__file__).resolve().parents[2]


def eval_cfg(tmp_path, *overrides, name="run"):
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(
            "evaluate",
            overrides=[
                "scale=test",
                f"eval.out_dir={tmp_path / name}",
                f"eval.dataset_dir={tmp_path / 'no_dataset'}",
                "eval.progress=false",
                *overrides,
            ],
        )
    return OmegaConf.to_container(cfg, resolve=True)


def outcome_fields(rows):
    """Rows without wall-clock timings, keyed by trial id."""
    return {
        r["trial_id"]: {k: v for k, v in r.items() if k not in TIMING_FIELDS and k != "variant"}
        for r in rows
    }


def same_rows(a, b):
    a, b = outcome_fields(a), outcome_fields(b)
    assert a.keys() == b.keys()
    for tid in a:
        for k, v in a[tid].items():
            w = b[tid][k]
            if isinstance(v, float) and math.isnan(v):
                assert isinstance(w, float) and math.isnan(w), (tid, k)
            else:
                assert v == w, (tid, k, v, w)


def test_every_variant_gets_the_same_terrains_and_pairs(tmp_path):
    base = eval_cfg(tmp_path, "experiment=baseline_dagger", name="a")
    other = eval_cfg(tmp_path, "experiment=oracle_dagger", name="b")
    assert plan_trials(base) == plan_trials(other)
    specs = plan_trials(base)
    # 2 presets × 1 terrain × 2 pairs, ids name them
    assert [s.trial_id for s in specs] == [
        "benign-0000-00",
        "benign-0000-01",
        "complex-0000-00",
        "complex-0000-01",
    ]
    a = evaluate(base, LocalRunner(1))
    b = evaluate(other, LocalRunner(1))
    ra = read_trials_csv(a.out_dir / "trials.csv")
    rb = read_trials_csv(b.out_dir / "trials.csv")
    for x, y in zip(ra, rb, strict=True):
        for k in (
            "trial_id",
            "terrain_seed",
            "start_x",
            "start_y",
            "start_psi",
            "goal_x",
            "goal_y",
        ):
            assert x[k] == y[k]
        assert 8.0 <= x["straight_m"] <= 11.0  # eval/test.yaml distances
    assert all(r["safety_violations"] == 0 for r in ra + rb)
    assert {r["variant"] for r in rb} == {"oracle_dagger"}
    agg = json.loads((b.out_dir / "aggregate.json").read_text())
    assert set(agg["by_class"]) == {"benign", "complex"}
    # One terrain per class, its two pairs alike draws of it: no interval is claimed.
    benign = agg["by_class"]["benign"]
    assert benign["trials"] == 2 and benign["success_rate_pct_ci"] == [None, None]
    assert benign["ace_checks_per_cycle_ci"] == [None, None]
    assert agg["config"]["heuristic"] == "oracle" and agg["config"]["min_ace_checks"] == 0


def test_test_terrains_are_checked_against_training_seeds(tmp_path):
    cfg = eval_cfg(tmp_path, "experiment=baseline_dagger")
    specs = plan_trials(cfg)
    assert check_disjoint_from_training(specs, cfg) >= cfg["dataset"]["n_terrains"]
    # a dataset whose index.json lists one of the test seeds: refused, naming the fix
    ds = tmp_path / "no_dataset"
    ds.mkdir()
    (ds / "index.json").write_text(json.dumps({"terrain_seeds": [1, specs[2].terrain_seed]}))
    with pytest.raises(ValueError, match="choose another eval.seed"):
        check_disjoint_from_training(specs, cfg)
    with pytest.raises(ValueError, match="training terrain seeds"):
        evaluate(cfg, LocalRunner(1))
    assert not (tmp_path / "run" / "trials.csv").exists()


def test_a_killed_run_resumes_without_losing_or_repeating_trials(tmp_path):
    cfg = eval_cfg(tmp_path, "experiment=baseline_dagger")
    calls = []

    def kill_after_two(done, total):
        calls.append(done)
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        evaluate(cfg, LocalRunner(1), progress=kill_after_two)
    trials = tmp_path / "run" / "trials"
    assert len(list(trials.glob("*.json"))) == 2 and not list(trials.glob(".*tmp"))
    assert not (tmp_path / "run" / "trials.csv").exists()  # no table from a partial run
    resumed = evaluate(cfg, LocalRunner(1))
    assert resumed.n_run == 2 and resumed.n_trials == 4
    # Each trial records how many ran beside it: the run's time covers both sittings.
    run = resumed.aggregate["run"]
    assert run["parallelism"] == 1 and run["trials_run"] == 2
    assert run["sittings_wall_s"] == pytest.approx(run["trial_wall_s_sum"])
    rows = read_trials_csv(resumed.out_dir / "trials.csv")
    assert sorted(r["trial_id"] for r in rows) == sorted({r["trial_id"] for r in rows})
    fresh = evaluate(eval_cfg(tmp_path, "experiment=baseline_dagger", name="fresh"), LocalRunner(1))
    same_rows(rows, read_trials_csv(fresh.out_dir / "trials.csv"))
    # the same folder with another configuration is refused
    other = eval_cfg(tmp_path, "experiment=oracle_dagger", "eval.name=x", name="run")
    with pytest.raises(ValueError, match="pass eval.on_config_change=restart to discard"):
        evaluate(other)
    other["eval"]["on_config_change"] = "restart"
    assert evaluate(other, LocalRunner(1)).n_run == 4  # the old trials were discarded


@pytest.mark.slow  # starts a local Ray cluster: minutes on 2 cores
def test_backends_give_identical_trials(tmp_path):
    """In-process, a 2-process pool, a local 2-CPU Ray cluster and an existing cluster joined
    with address=auto: the same trials, the same results. (One test: Ray clusters on one
    machine must not overlap.)"""
    cfg = eval_cfg(tmp_path, "experiment=sobel_dagger", name="serial")
    serial = read_trials_csv(evaluate(cfg, LocalRunner(1)).out_dir / "trials.csv")
    for name, runner in (
        ("local2", LocalRunner(2)),
        ("ray", RayRunner(num_cpus=2, batch_size=1)),
    ):
        cfg2 = eval_cfg(tmp_path, "experiment=sobel_dagger", name=name)
        same_rows(serial, read_trials_csv(evaluate(cfg2, runner).out_dir / "trials.csv"))
    ray_bin = str(Path(sys.executable).parent / "ray")
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    head = [ray_bin, "start", "--head", "--num-cpus=2", "--include-dashboard=false"]
    subprocess.run(head, check=True, capture_output=True, timeout=120, env=env)
    try:
        cfg3 = eval_cfg(tmp_path, "experiment=sobel_dagger", "runner=ray", name="joined")
        cfg3["runner"]["address"] = "auto"
        joined = evaluate(cfg3)
        same_rows(serial, read_trials_csv(joined.out_dir / "trials.csv"))
    finally:
        subprocess.run([ray_bin, "stop", "--force"], capture_output=True, timeout=120, env=env)


def test_runner_configs_build_and_bad_ones_name_the_fix():
    for name in ("local", "ray"):
        cfg = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "runner" / f"{name}.yaml"))
        assert type(make_runner(cfg)).__name__.lower().startswith(name)
    with pytest.raises(ValueError, match="runner=local or runner=ray"):
        make_runner({"kind": "slurm"})
    with pytest.raises(ValueError, match="valid: workers"):
        make_runner({"kind": "local", "wokers": 2})


def test_wilson_and_bootstrap_intervals():
    # Wilson 8/10: centre (0.8 + 1.92/10) / 1.384 = 0.7168, half 0.2266 -> [49.0, 94.3] %
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(49.0, abs=0.1) and hi == pytest.approx(94.3, abs=0.1)
    assert wilson_interval(0, 5)[0] == 0.0 and wilson_interval(5, 5)[1] == 100.0
    rng = np.random.default_rng(0)
    trials = [
        {
            "terrain_class": "benign",
            "success": bool(rng.uniform() < 0.7),
            "cycles": int(rng.integers(5, 40)),
            "ace_checks_per_cycle": float(rng.uniform(20, 300)),
            "overthink_rate_pct": float(rng.uniform(0, 50)),
            "paths_evaluated_per_cycle": 3.0,
            "planning_ms_per_cycle": 40.0,
            "path_inefficiency_pct": float(rng.uniform(0, 30)),
            "safety_violations": 0,
        }
        for _ in range(40)
    ]
    a = aggregate(trials, ci=True)["benign"]
    b = aggregate(trials, ci=True)["benign"]
    assert json.dumps(a) == json.dumps(b)  # seeded bootstrap (NaN-safe comparison)
    for m in ("ace_checks_per_cycle", "overthink_rate_pct", "path_inefficiency_pct"):
        lo, hi = a[f"{m}_ci"]
        assert lo < a[m] < hi


def hill() -> np.ndarray:
    """A 40 m × 40 m hill at 1 m/cell (Grid convention), 3 m high in the middle."""
    y, x = np.mgrid[0:40, 0:40].astype(float)
    return (3.0 * np.exp(-((x - 20) ** 2 + (y - 20) ** 2) / 200.0)).astype(np.float32)


def write_dem(path: Path) -> None:
    np.save(path, hill())


def run_evaluate(out: Path, *overrides: str) -> subprocess.CompletedProcess:
    """`python -m pipelines.evaluate` of Baseline at test scale on a 0.1 m map, one worker."""
    cmd = [sys.executable, "-m", "pipelines.evaluate", "scale=test", "experiment=baseline",
           "terrain.target_resolution=0.1", f"eval.out_dir={out}", "eval.progress=false",
           "runner.workers=1", *overrides]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)


def test_evaluate_drives_a_real_dem_from_the_command_line(tmp_path):
    dem = tmp_path / "hill.npy"
    write_dem(dem)
    on_dem = (
        "terrain=dem",
        "terrain.resolution=1.0",
        "terrain.rocks.k=0.03",
        "eval.edge_margin_m=10",
    )
    r = run_evaluate(tmp_path / "dem", *on_dem, f"terrain.path={dem}")
    assert r.returncode == 0, r.stderr[-2000:]
    rows = read_trials_csv(tmp_path / "dem" / "trials.csv")
    assert len(rows) == 2 and {x["terrain_class"] for x in rows} == {"dem:hill"}
    assert all(x["safety_violations"] == 0 and x["cycles"] > 0 for x in rows)
    assert "dem:hill" in r.stdout
    # a missing DEM, a bad runner: exit 2 with the fix, no traceback
    for i, (bad, hint) in enumerate(
        (
            (["terrain.path=/nope.npy"], "does not exist"),
            ([f"terrain.path={dem}", "runner.kind=dask"], "runner=local or runner=ray"),
            ([f"terrain.path={dem}", "terrain.crop=[30,30,20,20]"], "terrain.crop"),
        )
    ):
        r = run_evaluate(tmp_path / f"bad{i}", *on_dem, *bad)
        assert r.returncode == 2 and hint in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_slurm_launcher_config_composes():
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(
            "evaluate",
            overrides=["hydra/launcher=slurm", "scale=test"],
            return_hydra_config=True,
        )
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert launcher.cpus_per_task == 32 and launcher.timeout_min == 240


def test_a_new_model_file_is_a_new_configuration(tmp_path):
    from mlnav.sim.montecarlo import config_fingerprint

    model = tmp_path / "h.onnx"
    model.write_bytes(b"weights v1")
    cfg = eval_cfg(tmp_path, "experiment=mlnav_dagger", f"heuristic.model_path={model}")
    before = config_fingerprint(cfg)
    assert config_fingerprint(cfg) == before
    model.write_bytes(b"weights v2")  # retrained, exported to the same path
    assert config_fingerprint(cfg) != before


def test_a_run_that_fails_before_its_first_trial_leaves_its_folder_unclaimed(tmp_path):
    """A corrupt model fails in the first trial; the fixed rerun (a new model file, so a new
    configuration) must find the folder free, not "holding another configuration"."""
    from mlnav.sim.montecarlo import TrialStore, config_fingerprint

    model = tmp_path / "h.onnx"
    model.write_bytes(b"not an onnx file")
    cfg = eval_cfg(tmp_path, "experiment=mlnav_dagger", f"heuristic.model_path={model}")
    with pytest.raises(ValueError, match="not a valid ONNX file"):
        evaluate(cfg, LocalRunner(1))
    out = tmp_path / "run"
    assert not any(out.iterdir())  # no marker, no trials folder
    model.write_bytes(b"re-exported weights")
    TrialStore(out, config_fingerprint(cfg))  # the fixed configuration claims it


def test_an_ad_hoc_run_writes_outside_the_pipelines_folder(tmp_path):
    """reports/eval/<variant> belongs to the DVC stages (dvc.yaml passes eval.out_dir); a DEM
    or ad-hoc run defaults to its own folder, named by scale, terrain and experiment."""
    import yaml

    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        for scale in ("test", "demo", "paper"):
            for terrain in ("suite", "dem"):
                overrides = [f"scale={scale}", f"terrain={terrain}", "experiment=mlnav_dagger"]
                out = compose("evaluate", overrides=overrides).eval.out_dir
                assert out == f"outputs/eval/{scale}/{terrain}/mlnav_dagger"
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    for name in ("evaluate_classic", "evaluate_learned"):
        assert "eval.out_dir=reports/eval/${item}" in stages[name]["do"]["cmd"]


def test_map_heuristics_use_the_simulators_resolution_on_a_dem(tmp_path):
    """On a DEM, terrain.resolution is the file's (1 m); the planner's map, ACE and the
    heuristics use terrain.target_resolution, the simulator's."""
    from mlnav.sim.drive import build_planner

    dem = tmp_path / "hill.npy"
    write_dem(dem)
    dem_args = ["terrain=dem", f"terrain.path={dem}", "terrain.resolution=1.0"]
    for experiment in ("oracle_dagger", "sobel_dagger", "mlnav_dagger"):
        cfg = eval_cfg(tmp_path, f"experiment={experiment}", *dem_args)
        assert cfg["heuristic"]["resolution"] == cfg["terrain"]["target_resolution"] == 0.05
    for experiment in ("oracle_dagger", "sobel_dagger"):
        cfg = eval_cfg(tmp_path, f"experiment={experiment}", *dem_args)
        assert build_planner(cfg, 0.05).heuristic.name == experiment.split("_")[0]
    # The oracle drives the DEM end to end (a coarser simulator map keeps it short).
    cfg = eval_cfg(
        tmp_path,
        "experiment=oracle_dagger",
        *dem_args,
        "terrain.target_resolution=0.1",
        "eval.edge_margin_m=10",
        "eval.pairs_per_terrain=1",
        name="oracle_dem",
    )
    rows = read_trials_csv(evaluate(cfg, LocalRunner(1)).out_dir / "trials.csv")
    assert len(rows) == 1 and rows[0]["terrain_class"] == "dem:hill"
    assert rows[0]["safety_violations"] == 0 and rows[0]["cycles"] > 0


def test_evaluate_drives_a_real_terrain_suite_from_the_command_line(tmp_path):
    """terrain=real: two windows of one GeoTIFF, each its own class, pooled as class real; a
    repeated or interrupted run drives no trial twice; a bad window fails before any trial."""
    from tests.terrain.test_dem import _write_geotiff

    dem = tmp_path / "hill.tif"
    _write_geotiff(dem, hill(), 1.0)

    def windows(path=dem, crop=(16, 16, 24, 24)):
        a = f"{{name:hill_sw,path:'{dem}',crop:[0,0,24,24],k:0.03,n_pairs:1,seed:1}}"
        b = f"{{name:hill_ne,path:'{path}',crop:[{','.join(map(str, crop))}],k:0.03,n_pairs:1,seed:2}}"
        return f"terrain.windows=[{a},{b}]"

    def run(out, *overrides):
        return run_evaluate(out, "terrain=real", *overrides)

    out = tmp_path / "real"
    r = run(out, windows())
    assert r.returncode == 0, r.stderr[-2000:]
    rows = read_trials_csv(out / "trials.csv")
    assert [x["trial_id"] for x in rows] == ["real-hill_sw-00", "real-hill_ne-00"]
    assert [x["terrain_class"] for x in rows] == ["dem:hill_sw", "dem:hill_ne"]
    assert all(x["safety_violations"] == 0 and x["cycles"] > 0 for x in rows)
    assert 16.0 <= rows[1]["start_x"] <= 40.0  # the window keeps the file's frame
    agg = json.loads((out / "aggregate.json").read_text())
    assert set(agg["by_class"]) == {"dem:hill_sw", "dem:hill_ne", "real"}
    assert agg["by_class"]["real"]["trials"] == 2 and agg["all"] == agg["by_class"]["real"]
    # the same windows and pairs for every variant, the same ids on every planning
    cfgs = [
        eval_cfg(tmp_path, f"experiment={e}", "terrain=real", windows())
        for e in ("baseline", "oracle_dagger")
    ]
    assert plan_trials(cfgs[0]) == plan_trials(cfgs[1])
    assert [s.trial_id for s in plan_trials(cfgs[0])] == [x["trial_id"] for x in rows]
    # repeated: nothing runs; a trial lost (a killed run): only it runs, to the same result
    assert run(out, windows()).stdout.startswith("baseline: 2 trials (0 run now")
    (out / "trials" / "real-hill_ne-00.json").unlink()
    r = run(out, windows())
    assert r.stdout.startswith("baseline: 2 trials (1 run now"), r.stdout
    same_rows(rows, read_trials_csv(out / "trials.csv"))
    # a missing file, a crop off the DEM: exit 2 naming the window and the fix, no trial
    for i, (bad, hints) in enumerate(
        (
            (windows(path=tmp_path / "nope.tif"), ("terrain.windows[1].path", "does not exist")),
            (windows(crop=(30, 30, 24, 24)), ("terrain.windows[1] (hill_ne)", "leaves the DEM")),
        )
    ):
        r = run(tmp_path / f"bad{i}", bad)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert all(h in r.stderr for h in hints), r.stderr
        assert not list((tmp_path / f"bad{i}").glob("trials/*.json"))


def test_real_pairs_per_window_takes_the_first_pairs_of_each_window(tmp_path):
    """eval.real_pairs_per_window (the demo's 3): the first pairs of every window of the
    suite, the same trials (ids, seeds) as the whole suite's; 0 is an error naming the key."""
    whole = plan_trials(eval_cfg(tmp_path, "terrain=real"))
    per_window = {}
    for s in whole:
        per_window.setdefault(s.terrain_name, []).append(s)
    first = plan_trials(eval_cfg(tmp_path, "terrain=real", "eval.real_pairs_per_window=2"))
    assert first == [s for specs in per_window.values() for s in specs[:2]]
    assert len(per_window) == 4 and len(first) == 8 < len(whole)
    with pytest.raises(ValueError, match="eval.real_pairs_per_window must be >= 1"):
        plan_trials(eval_cfg(tmp_path, "terrain=real", "eval.real_pairs_per_window=0"))


def test_a_missing_window_is_skipped_and_recorded_only_when_asked(tmp_path):
    """eval.skip_missing_terrain=true (dvc.yaml's evaluate_real): a window whose file is absent
    is not run and is recorded as "skipped: <file> not found"; the others run and pool as
    class real. Every window absent: no trial, no class, the records. By default a missing
    file stays an error."""
    from tests.terrain.test_dem import _write_geotiff

    y, x = np.mgrid[0:40, 0:40].astype(float)
    dem = tmp_path / "hill.tif"
    hill = 3.0 * np.exp(-((x - 20) ** 2 + (y - 20) ** 2) / 200.0)
    _write_geotiff(dem, hill.astype(np.float32), 1.0)
    absent = tmp_path / "absent.tif"

    def suite(first, second):
        a = f"{{name:hill_sw,path:'{first}',crop:[0,0,24,24],k:0.03,n_pairs:1,seed:1}}"
        b = f"{{name:hill_ne,path:'{second}',crop:[16,16,24,24],k:0.03,n_pairs:1,seed:2}}"
        return ["terrain=real", "terrain.target_resolution=0.1", f"terrain.windows=[{a},{b}]"]

    with pytest.raises(ValueError, match=r"terrain.windows\[1\].path .* does not exist"):
        evaluate(eval_cfg(tmp_path, *suite(dem, absent), name="strict"), LocalRunner(1))
    cfg = eval_cfg(tmp_path, *suite(dem, absent), "eval.skip_missing_terrain=true", name="one")
    s = evaluate(cfg, LocalRunner(1))
    record = {
        "window": "hill_ne",
        "terrain_class": "dem:hill_ne",
        "path": str(absent),
        "reason": f"skipped: {absent} not found",
    }
    assert s.aggregate["skipped"] == [record]
    assert set(s.aggregate["by_class"]) == {"dem:hill_sw", "real"}
    rows = read_trials_csv(s.out_dir / "trials.csv")
    assert [r["trial_id"] for r in rows] == ["real-hill_sw-00"]
    on_disk = json.loads((s.out_dir / "aggregate.json").read_text())
    assert on_disk["skipped"] == [record] and on_disk["trials"] == 1

    cfg = eval_cfg(tmp_path, *suite(absent, absent), "eval.skip_missing_terrain=true", name="none")
    s = evaluate(cfg, LocalRunner(1))
    assert s.n_trials == 0 and s.aggregate["by_class"] == {}
    assert [r["window"] for r in s.aggregate["skipped"]] == ["hill_sw", "hill_ne"]
    assert read_trials_csv(s.out_dir / "trials.csv") == []
    assert (s.out_dir / "trials.csv").read_text().startswith("variant,trial_id,")
