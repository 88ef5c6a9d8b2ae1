"""Paper Table II: two tiny models trained on the test-scale dataset compared, the compact
headline table, and the Hydra callback that compares what a training multirun trained."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.experimental.callback import Callback
from hydra.utils import get_class

from mlnav.hardware import describe_cpu
from mlnav.report.table2 import CompareCallback, compare_models, headline_table
from tests.models.test_train import train_cfg
from tests.report.fakes import models_md_of_five_models

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    """The test-scale dataset the models train on."""
    from omegaconf import OmegaConf

    from mlnav.data.generate import make_dataset

    out = tmp_path_factory.mktemp("ds") / "dataset"
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("make_dataset", overrides=["scale=test", f"dataset.out_dir={out}"])
    make_dataset(OmegaConf.to_container(cfg, resolve=True), progress=False)
    return out


def test_the_training_multirun_compares_through_the_report_callback():
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", return_hydra_config=True)
    target = cfg.hydra.callbacks.compare_models._target_
    assert get_class(target) is CompareCallback and issubclass(CompareCallback, Callback)


def test_the_headline_keeps_the_main_columns_of_models_md():
    t = headline_table(models_md_of_five_models())
    assert t.header == [
        "Model",
        "Params",
        "Size (MB) ours / paper",
        "Val acc (%) ours / paper",
        "Val AUROC",
        "ORT 1-thread (ms)",
    ]
    # the refined U-Net has no paper value: a dash
    assert t.rows[1] == ["U-Net + refiner", "2,192,104", "9.0 / –", "76.8 / –", "0.503", "17.7"]
    assert headline_table("no table here") is None


def test_compare_writes_table_and_pictures(dataset_dir, tmp_path):
    """Two tiny models trained on the same data → reports/models.{md,csv} + 2 PNGs."""
    from mlnav.models.train import train

    models = tmp_path / "models"
    train(train_cfg(dataset_dir, models / "unet", "unet"))
    train(train_cfg(dataset_dir, models / "pspnet", "pspnet", "model.kwargs.psp_out_channels=16"))
    md = compare_models(models, dataset_dir, tmp_path / "reports")
    text = md.read_text()
    assert "| U-Net |" in text and "| PSPNet |" in text and "/ 95.1" in text  # paper value beside
    assert f"Measured on {describe_cpu()};" in text  # latency is the CPU's: named, ISA and all
    rows = (tmp_path / "reports" / "models.csv").read_text().splitlines()
    assert rows[0].startswith("model,params,onnx_mb") and len(rows) == 3
    for png in ("model_curves.png", "model_predictions.png"):
        assert (tmp_path / "reports" / png).stat().st_size > 10_000
