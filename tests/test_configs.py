"""Every config file composes and validates (lightning-hydra-template habit)."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mlnav.ace.ace import Ace, AceParams
from mlnav.ace.rover import rover_from_config
from mlnav.data.datamodule import training_window_mask
from mlnav.data.generate import DatasetSpec
from mlnav.models.train import full_crop_from_epoch
from mlnav.perception import PerceptionConfig
from mlnav.sim.montecarlo import plan_trials
from mlnav.terrain.synthetic import TERRAIN_SOURCES, available_presets, spec_from_config

CONF = Path(__file__).resolve().parents[1] / "conf"


def names(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


@pytest.mark.parametrize("scale", names("scale"))
@pytest.mark.parametrize("terrain", available_presets())
def test_make_dataset_config_composes_and_validates(scale, terrain):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("make_dataset", overrides=[f"scale={scale}", f"terrain={terrain}"])
    c = OmegaConf.to_container(cfg, resolve=True)
    t = spec_from_config(c["terrain"])
    ds = DatasetSpec.from_config(c["dataset"], t.resolution)
    rover = rover_from_config(c["rover"])
    Ace(rover, AceParams.from_config(c["ace"]), t.resolution)
    PerceptionConfig.from_config(c["perception"])
    assert ds.crop_size * t.resolution >= ds.min_crop_m
    assert t.size_m > 2 * ds.edge_margin_m  # room to place poses


def test_paper_scale_is_the_papers_dataset():
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("make_dataset", overrides=["scale=paper"])
    assert (cfg.dataset.n_terrains, cfg.dataset.n_pairs, cfg.dataset.n_val_pairs) == (
        1500,
        12000,
        2500,
    )
    assert cfg.terrain.resolution == 0.05


@pytest.mark.parametrize("scale", names("scale"))
def test_training_windows_fit_the_scales_crop(scale):
    """A scale's training window (data.train_crop) fits its dataset's crop and holds labels:
    the datamodule's checks, run here on the configs instead of hours into a pipeline."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        train = compose("train", overrides=[f"scale={scale}"])
        data = compose("make_dataset", overrides=[f"scale={scale}"])
    full_crop_from_epoch(train.train.max_epochs, train.data.full_crop_epochs or 0)
    tc = train.data.train_crop
    if tc is None:
        return
    rover = OmegaConf.to_container(data.rover, resolve=True)
    ace = OmegaConf.to_container(data.ace, resolve=True)
    mask = training_window_mask(tc, data.dataset.crop_size, rover, ace, data.terrain.resolution)
    assert mask.shape == (8, tc, tc) and mask.any()


def test_training_window_checks_name_the_fix():
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        data = compose("make_dataset", overrides=["scale=demo"])
    rover = OmegaConf.to_container(data.rover, resolve=True)
    ace = OmegaConf.to_container(data.ace, resolve=True)
    for bad in (150, 320, 0):
        with pytest.raises(ValueError, match="multiple of 32"):
            training_window_mask(bad, 320, rover, ace, 0.05)
    with pytest.raises(ValueError, match="smaller than the rover's ACE footprint"):
        training_window_mask(32, 320, rover, ace, 0.05)
    with pytest.raises(ValueError, match="must lie in 0..train.max_epochs"):
        full_crop_from_epoch(4, 5)
    assert full_crop_from_epoch(8, 0) is None and full_crop_from_epoch(8, 1) == 7


def test_preview_terrain_config_composes():
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("preview_terrain", overrides=["terrain=complex", "seed=3"])
    assert cfg.out == "reports/terrain_complex_3.png"


def test_terrain_group_is_presets_plus_sources():
    assert set(names("terrain")) == set(available_presets()) | set(TERRAIN_SOURCES)


@pytest.mark.parametrize("scale", names("scale"))
@pytest.mark.parametrize("experiment", names("experiment"))
def test_evaluate_config_composes_for_every_variant(scale, experiment):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("evaluate", overrides=[f"scale={scale}", f"experiment={experiment}"])
    c = OmegaConf.to_container(cfg, resolve=True)
    assert c["eval"]["name"] == c["experiment_name"] == experiment
    specs = plan_trials(c)
    presets = c["terrain"]["presets"]
    assert len(specs) == len(presets) * c["eval"]["n_terrains"] * c["eval"]["pairs_per_terrain"]
    assert c["eval"]["min_distance_m"] < c["eval"]["max_distance_m"]
    # the map the learned heuristic expects is the terrain's
    assert (
        c["heuristic"].get("resolution", c["terrain"]["resolution"]) == c["terrain"]["resolution"]
    )


def test_real_terrain_suite_composes_and_every_window_loads():
    """conf/terrain/real.yaml: distinct windows and trial ids, none checked against training
    seeds; every window loads from the shared Gale DEM (its paths are relative to the repo
    root, ../shared/...; $MLNAV_SHARED points elsewhere)."""
    from mlnav.sim.montecarlo import check_disjoint_from_training
    from mlnav.terrain.real import load_window_truth
    from tests.terrain.test_dem import _shared_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("evaluate", overrides=["scale=full", "terrain=real"])
        demo = compose("evaluate", overrides=["scale=demo", "terrain=real"])
    c = OmegaConf.to_container(cfg, resolve=True)
    windows = c["terrain"]["windows"]
    specs = plan_trials(c)
    assert len(windows) >= 4 and len(specs) == sum(w["n_pairs"] for w in windows)
    # the demo drives the first eval.real_pairs_per_window pairs of each window
    at_most = demo.eval.real_pairs_per_window
    demo_specs = plan_trials(OmegaConf.to_container(demo, resolve=True))
    assert len(demo_specs) == sum(min(w["n_pairs"], at_most) for w in windows) < len(specs)
    assert len({s.trial_id for s in specs}) == len(specs)
    assert all(s.trial_id.startswith(f"real-{s.terrain_name}-") for s in specs)
    assert [180, 60, 70, 70] in [w["crop"] for w in windows]
    check_disjoint_from_training(specs, c)  # real windows are never training terrains
    shared = _shared_dir()
    if shared is None:
        pytest.skip("shared Gale DEM absent (set MLNAV_SHARED to the folder holding data/)")
    for w in windows:
        w["path"] = str(shared / Path(w["path"]).relative_to("../shared"))
    for i, w in enumerate(windows):
        grid, summary = load_window_truth(c["terrain"], i)
        assert grid.shape == (1400, 1400) and grid.origin == tuple(map(float, w["crop"][:2]))
        assert summary["terrain_class"] == f"dem:{w['name']}" and summary["k"] == 0.05
        assert "rock_height" in grid.layers


@pytest.mark.parametrize("scale", names("scale"))
def test_the_pipelines_evaluate_commands_compose_at_every_scale(scale):
    """Every evaluate stage of dvc.yaml, its command's overrides as written, composes at
    every scale (a key one eval section lacks fails here, not hours into ``make full``)."""
    import shlex

    import yaml

    stages = yaml.safe_load((CONF.parent / "dvc.yaml").read_text())["stages"]
    commands = {name: s["do"]["cmd"] for name, s in stages.items() if name.startswith("evaluate")}
    assert len(commands) == 4
    for name, cmd in commands.items():
        item = "mlnav_dagger" if "learned" in name else "baseline"
        cmd = cmd.replace("${item}", item).replace("${scale}", scale).replace("${workers}", "2")
        args = shlex.split(cmd)
        overrides = args[args.index("pipelines.evaluate") + 1 :]
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            cfg = compose("evaluate", overrides=overrides)
        assert cfg.eval.out_dir.endswith(item) and cfg.scale_name == scale, name
