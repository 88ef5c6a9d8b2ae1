"""The deployed heuristic's recipe, as `dvc repro` at `scale: paper` runs it: each stage's
command in dvc.yaml composed with Hydra at that scale, and the chain checked (what is trained,
what is refined, what is exported), beside the demo scale's; and Table III's stages on the
real-terrain suite against params.yaml, the configs and the report stage."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
CONF = str(ROOT / "conf")
DVC = yaml.safe_load((ROOT / "dvc.yaml").read_text())
PARAMS = yaml.safe_load((ROOT / "params.yaml").read_text())


def stage_command(stage: str, scale: str, item: str | None = None) -> tuple[str, list[str]]:
    """(Hydra config name, overrides) of ``python -m pipelines.<name> ...`` in the stage's
    command, with DVC's ``${scale}``, ``${item}`` and ``${workers}`` filled in."""
    spec = DVC["stages"][stage]
    cmd = (spec["do"] if "foreach" in spec else spec)["cmd"]
    cmd = cmd.replace("${scale}", scale).replace("${item}", item or "")
    cmd = cmd.replace("${workers}", str(PARAMS["workers"]))
    words = shlex.split(cmd.split("&&")[0])
    module = words[words.index("-m") + 1]
    assert module.startswith("pipelines.")
    return module.removeprefix("pipelines."), words[words.index("-m") + 2 :]


def composed(stage: str, scale: str, item: str | None = None) -> dict:
    name, overrides = stage_command(stage, scale, item)
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(name, overrides=overrides)
    return OmegaConf.to_container(cfg, resolve=True)


def deps(stage: str, item: str | None = None) -> list[str]:
    spec = DVC["stages"][stage]
    listed = (spec["do"] if "foreach" in spec else spec)["deps"]
    return [d.replace("${item}", item or "") for d in listed]


def outs(stage: str, item: str | None = None) -> dict[str, dict]:
    spec = DVC["stages"][stage]
    listed = (spec["do"] if "foreach" in spec else spec)["outs"]
    out = {}
    for entry in listed:
        path, opts = next(iter(entry.items())) if isinstance(entry, dict) else (entry, {})
        out[path.replace("${item}", item or "")] = opts or {}
    return out


@pytest.mark.parametrize("scale", ["full", "paper"])
def test_the_deployed_scales_train_the_unet_by_its_recipe_and_the_others_at_the_scale(scale):
    from mlnav.models.components.unet import UNet
    from mlnav.models.factory import build_model

    assert DVC["stages"]["train"]["foreach"] == "${models}"
    assert PARAMS["models"] == ["unet", "segnet", "deeplabv3plus", "pspnet"]
    unet = composed("train", scale, "unet")
    assert unet["out_dir"] == "models/unet"
    assert unet["model"]["kwargs"]["widths"] == [8, 16, 32, 64, 128]
    data, train = unet["data"], unet["train"]
    assert data["train_crop"] == 160 and data["val_subset"] == 160
    assert 0 < data["full_crop_epochs"] < train["max_epochs"]  # windows, then whole crops
    assert train["ema_decay"] == 0.999 and train["compile"] is True
    model = build_model("unet", **unet["model"]["kwargs"])
    assert isinstance(model, UNet) and model.widths == [8, 16, 32, 64, 128]
    for name in PARAMS["models"][1:]:  # the comparison's models: the scale's schedule only
        other = composed("train", scale, name)
        assert other["model"]["name"] == name and "widths" not in other["model"]["kwargs"]
        # full: 160² windows like the U-Net's; paper: whole crops (conf/scale/paper.yaml)
        assert other["data"]["train_crop"] == (None if scale == "paper" else 160)
        assert other["data"]["full_crop_epochs"] == 0 and other["train"]["ema_decay"] is None
    # resumable: a killed run keeps its checkpoints (persist) and resumes its own config
    _, overrides = stage_command("train", scale, "unet")
    assert "train.on_config_change=restart" in overrides
    kept = outs("train", "unet")
    assert kept["models/unet/last.ckpt"]["persist"] and kept["models/unet/best.ckpt"]["persist"]
    assert "conf/recipe" in deps("train", "unet")


@pytest.mark.parametrize("scale", ["full", "paper"])
def test_the_deployed_scales_refine_the_trained_unet_and_export_the_pair(scale):
    refine = composed("refine", scale)
    assert refine["checkpoint"] == "models/unet/best.ckpt"  # the train@unet output
    assert refine["checkpoint"] in outs("train", "unet") and refine["checkpoint"] in deps("refine")
    assert {k: refine["refiner"][k] for k in ("fraction", "hidden", "train_crops")} == {
        "fraction": 0.1,
        "hidden": 16,
        "train_crops": 192,
    }
    assert refine["refiner"]["max_poses_per_crop"] == 60000
    refined = f"{refine['out_dir']}/best.ckpt"
    assert refined == "models/unet_refined/best.ckpt" and refined in outs("refine")
    export = composed("export", scale)
    assert export["checkpoint"] == refined and refined in deps("export")
    assert export["out"] == "models/heuristic.onnx" in outs("export")
    for stage in ("evaluate_learned", "report"):
        assert "models/heuristic.onnx" in deps(stage)


def test_demo_scale_deploys_the_plain_unet_and_refines_it_with_the_defaults():
    export = composed("export", "demo")
    assert export["checkpoint"] == "models/unet/best.ckpt" in deps("export")
    refine = composed("refine", "demo")
    assert refine["refiner"]["fraction"] == 0.2 and refine["refiner"]["hidden"] == 32
    unet = composed("train", "demo", "unet")
    assert unet["model"]["kwargs"]["widths"] is None and unet["model"]["kwargs"]["base_channels"]
    assert unet["train"]["ema_decay"] is None and not unet["train"]["compile"]
    assert unet["data"]["full_crop_epochs"] == 0


@pytest.mark.parametrize("scale", sorted(p.stem for p in (ROOT / "conf" / "scale").glob("*.yaml")))
def test_every_scale_deploys_a_checkpoint_the_export_stage_depends_on(scale):
    export = composed("export", scale)
    assert export["checkpoint"] in deps("export"), export["checkpoint"]
    assert f"conf/scale/{scale}.yaml" in [d.replace("${scale}", scale) for d in deps("export")]


def test_every_recipe_names_a_model_and_a_scale():
    """conf/recipe/<model>_<scale>.yaml is optional in conf/train.yaml: a misspelt name would
    be skipped without a word, so each file must name a model and a scale that exist."""
    models = {p.stem for p in (ROOT / "conf" / "model").glob("*.yaml")}
    scales = {p.stem for p in (ROOT / "conf" / "scale").glob("*.yaml")}
    recipes = sorted(p.stem for p in (ROOT / "conf" / "recipe").glob("*.yaml"))
    assert recipes == ["segnet_demo", "unet_full", "unet_paper"]
    assert all(r in {f"{m}_{s}" for m in models for s in scales} for r in recipes), recipes


@pytest.mark.parametrize("stage", ["evaluate_real_classic", "evaluate_real_learned"])
def test_the_real_terrain_stages_run_the_suite_and_skip_an_absent_dem(stage):
    """Table III's stages: each variant of its params.yaml list is an experiment, run on
    terrain=real into reports/eval_real/<variant>, a missing window recorded (not an error);
    only the learned variants depend on the ONNX model."""
    kind = stage.removeprefix("evaluate_real_")
    listed = PARAMS[f"variants_real_{kind}"]
    assert DVC["stages"][stage]["foreach"] == f"${{variants_real_{kind}}}"
    experiments = {p.stem for p in (ROOT / "conf" / "experiment").glob("*.yaml")}
    for item in listed:
        assert item in experiments
        cfg = composed(stage, "test", item)
        assert cfg["terrain"]["name"] == "real" and cfg["eval"]["skip_missing_terrain"] is True
        assert cfg["eval"]["out_dir"] == f"reports/eval_real/{item}"
        assert cfg["eval"]["on_config_change"] == "restart"
        assert (cfg["heuristic"]["kind"] == "learned") == (kind == "learned"), item
        assert ("models/heuristic.onnx" in deps(stage, item)) == (kind == "learned")
        assert {"conf/terrain", "mlnav/terrain", f"conf/experiment/{item}.yaml"} <= set(
            deps(stage, item)
        )
        kept = outs(stage, item)
        assert kept[f"reports/eval_real/{item}/trials"]["persist"]
    # the demo's variants of Table III, none twice
    real = PARAMS["variants_real_classic"] + PARAMS["variants_real_learned"]
    assert sorted(real) == ["baseline", "mlnav_dagger"]


def test_the_report_stage_reads_every_real_terrain_run():
    report = composed("report", "test")
    assert report["real_eval_dir"] == "reports/eval_real"
    # the folders of every variant's run, whichever the lists name
    assert {"reports/eval", "reports/eval_real"} <= set(deps("report"))
    # the default is the stage's folder: a plain `python -m pipelines.report` finds it too
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        assert compose("report").real_eval_dir == report["real_eval_dir"]


def make_variable(name: str) -> str:
    """A Makefile variable's value, its continuation lines joined."""
    text = (ROOT / "Makefile").read_text().replace("\\\n", " ")
    line = next(x for x in text.splitlines() if x.startswith(f"{name} :="))
    return line.split(":=", 1)[1]


def test_make_full_runs_every_variant_of_table_i_and_table_iii_at_full_scale(tmp_path):
    """`make full`: the shipped heuristic's recipe sets every experiment of Table I (each
    exactly once, classic and learned where their stages expect them) and Table III's four,
    on eval=full's 30 terrains per class, into params.yaml, then runs `dvc repro` (which
    resumes); the demo's lists are a subset."""
    from mlnav.report.evaluations import PAPER_VARIANTS
    from mlnav.report.table3 import TABLE3_VARIANTS
    from pipelines.set_params import set_params

    assignments = shlex.split(make_variable("FULL_PARAMS"))
    copy = tmp_path / "params.yaml"
    copy.write_text((ROOT / "params.yaml").read_text())
    set_params(copy, assignments)
    lists = yaml.safe_load(copy.read_text())
    assert lists["scale"] == "full"
    assert all(v.startswith("mlnav") for v in lists["variants_learned"])
    assert not any(v.startswith("mlnav") for v in lists["variants_classic"])
    table1 = lists["variants_classic"] + lists["variants_learned"]
    assert sorted(table1) == sorted(PAPER_VARIANTS) and len(set(table1)) == len(table1)
    table3 = lists["variants_real_classic"] + lists["variants_real_learned"]
    assert sorted(table3) == sorted(TABLE3_VARIANTS)
    for key in ("variants_classic", "variants_learned", "variants_real_classic"):
        assert set(PARAMS[key]) <= set(lists[key]), key
    makefile = (ROOT / "Makefile").read_text()
    assert "-m pipelines.set_params $(FULL_PARAMS)\n" in makefile
    assert "dvc exp run" not in makefile.split("\nfull:")[1].split("\n\n")[0]
    evaluate = composed("evaluate_classic", "full", "baseline")
    assert evaluate["eval"]["n_terrains"] >= 30 and evaluate["scale_name"] == "full"
