"""pipelines.release: the shipped heuristic's folder (ONNX file, model card, metrics) from a
run's outputs; a file the planner would refuse, or one over the size limit, is not shipped
and leaves the previous release whole; the planner's `auto` model path falls back to it."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mlnav.ace import ACE_VERSION
from mlnav.heuristic_contract import HeuristicMetadata, HeuristicMismatchError
from mlnav.report.model_card import release
from tests.report.fakes import fake_eval_dir

ROOT = Path(__file__).resolve().parents[2]
S = 32
MODELS_CSV = (
    "model,params,onnx_mb,train_acc,val_acc,val_balanced_acc,val_auroc,val_f1_fail,ort1_ms,"
    "train_minutes,epochs,device,paper_size_mb,paper_val_acc\n"
    "U-Net,1096052,4.51,83.1,84.2,86.1,0.9404,0.77,24.0,3.3,8,cpu,130,95.1\n"
    "SegNet,2000000,8.0,80.0,81.0,82.0,0.90,0.70,40.0,4.0,8,cpu,,\n"
)


def tiny_onnx(path: Path, ace_version: int) -> Path:
    import torch
    from torch import nn

    from mlnav.models.export import export_onnx

    model = nn.Conv2d(3, 8, 1).eval()
    meta = HeuristicMetadata(
        resolution=0.05, crop_size=S, model="unet", code_version="c0ffee", ace_version=ace_version
    )
    torch.manual_seed(0)
    export_onnx(model, path, input_size=S, metadata=meta, exporter="legacy")
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    tiny_onnx(d / "heuristic.onnx", ACE_VERSION)
    (d / "models.csv").write_text(MODELS_CSV)  # reports/models.csv's header
    (d / "index.json").write_text(json.dumps({"n_terrains": 24, "n_pairs": 192}))
    return d, fake_eval_dir(d)


def test_release_writes_the_model_its_card_and_metrics(run, tmp_path):
    d, ev = run
    out = tmp_path / "pretrained"
    info = release(
        d / "heuristic.onnx", d / "models.csv", [ev, d / "no_real_suite"], out,
        recipe="make demo", scale="demo", dataset_index=d / "index.json",
    )  # fmt: skip
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "heuristic.onnx", "metrics.json"]
    assert out.stat().st_mode & 0o777 == 0o755
    assert (out / "heuristic.onnx").read_bytes() == (d / "heuristic.onnx").read_bytes()
    assert not [p for p in tmp_path.iterdir() if p.name != "pretrained"]  # no temp folder left
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["metadata"]["ace_version"] == ACE_VERSION
    assert metrics["table2"]["model"] == "U-Net" and metrics["scale"] == "demo"
    # the closed loop of the fake runs: MLNav† 36 vs Baseline 400 checks on complex terrain
    ratio = metrics["closed_loop"]["complex"]["ratios"]["mlnav_dagger/baseline"]
    assert ratio["ratio"] == pytest.approx(0.09) and ratio["ci"] == pytest.approx([0.08, 0.10])
    assert set(metrics["closed_loop"]) == {"benign", "complex"}
    card = (out / "README.md").read_text()
    assert "`make demo` at scale **demo**, code `c0ffee`" in card
    assert "| U-Net | 1096052 | 4.51 | 84.2 | 86.1 | 0.940 | 24.0 | 8 |" in card
    assert (
        "| complex | 2 | 100 % / 36.0 | 50.0 % / 400 | – | 50.0 % / 20.0 | 0.09 [0.08, 0.10]"
        in card
    )
    assert "a U-Net that maps a" in card and "`pos_weight` = " in card and "uncommitted" not in card
    assert info["sha256"] == metrics["sha256"]


def test_a_stale_or_oversized_model_is_not_shipped(run, tmp_path):
    d, ev = run
    out = tmp_path / "pretrained"
    release(d / "heuristic.onnx", d / "models.csv", [ev], out, recipe="r", scale="demo")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    stale = tiny_onnx(tmp_path / "stale.onnx", ACE_VERSION + 1)
    with pytest.raises(HeuristicMismatchError, match="stale"):
        release(stale, d / "models.csv", [ev], out, recipe="r", scale="demo")
    with pytest.raises(ValueError, match=r"over the 0.0001 MB a shipped heuristic may take"):
        release(d / "heuristic.onnx", d / "models.csv", [ev], out, recipe="r", scale="demo",
                max_mb=0.0001)  # fmt: skip
    with pytest.raises(ValueError, match="no row for the deployed model 'U-Net \\+ refiner'"):
        release(d / "heuristic.onnx", d / "models.csv", [ev], out, recipe="r", scale="demo",
                refined=True)  # fmt: skip
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the old release, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pretrained", "stale.onnx"]


def test_release_cli_names_a_missing_run(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pipelines.release",
            f"onnx={tmp_path}/none.onnx",
            f"out_dir={tmp_path}/pretrained",
            'command="dvc exp run -S scale=paper"',
        ],  # fmt: skip
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={"HF_HUB_OFFLINE": "1", "PATH": ""},
    )
    assert r.returncode == 2, r.stderr
    assert "no exported model at" in r.stderr and "dvc repro" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "pretrained").exists()


def test_auto_model_path_prefers_the_trained_model_then_the_shipped_one(tmp_path, monkeypatch, run):
    from mlnav.planner import heuristics

    d, _ = run
    monkeypatch.chdir(tmp_path)
    shipped = tmp_path / "shipped" / "heuristic.onnx"
    monkeypatch.setattr(heuristics, "PRETRAINED_MODEL", shipped)
    with pytest.raises(FileNotFoundError, match="found neither a trained models/heuristic.onnx"):
        heuristics.resolve_model_path("auto")
    shipped.parent.mkdir()
    shipped.write_bytes((d / "heuristic.onnx").read_bytes())
    assert heuristics.resolve_model_path("auto") == shipped
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "heuristic.onnx").write_bytes(b"x")
    assert heuristics.resolve_model_path("auto") == Path("models/heuristic.onnx")
    assert heuristics.resolve_model_path("other.onnx") == Path("other.onnx")  # as given


def test_a_refined_release_counts_the_networks_epochs_and_the_refiners(run, tmp_path):
    d, ev = run
    csv = tmp_path / "models.csv"
    refined_row = "U-Net + refiner,1098229,4.6,85.0,88.5,86.0,0.947,0.78,30.0,1.0,6,cpu,,\n"
    csv.write_text(MODELS_CSV + refined_row)
    out = tmp_path / "pretrained"
    release(d / "heuristic.onnx", csv, [ev], out, recipe="make full", scale="full", refined=True)
    card = (out / "README.md").read_text()
    assert (
        "| U-Net + refiner | 1098229 | 4.60 | 88.5 | 86.0 | 0.947 | 30.0 | 8 + 6 (refiner) |"
        in card
    )
