"""`python -m pipelines.drive`: one small drive per variant family, picture and metrics."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SMALL = [
    "terrain=benign",
    "terrain.size_m=24",
    "drive.min_distance_m=8",
    "drive.max_distance_m=10",
    "drive.edge_margin_m=5",
    "sim.max_cycles=14",
]


@pytest.mark.parametrize("experiment", ["baseline_dagger", "oracle_dagger"])
def test_drive_writes_picture_metrics_and_video(tmp_path, experiment):
    cmd = [
        sys.executable,
        "-m",
        "pipelines.drive",
        f"experiment={experiment}",
        "seed=2",
        f"out_dir={tmp_path}",
        "video=true",
        *SMALL,
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    name = f"{experiment}_benign_2"
    m = json.loads((tmp_path / f"{name}.json").read_text())
    assert m["safety_violations"] == 0 and m["cycles"] > 0
    assert m["outcome"] in {"success", "no_path", "timeout_cycles", "timeout_distance"}
    assert (tmp_path / f"{name}.png").stat().st_size > 20_000
    assert (tmp_path / f"{name}.mp4").stat().st_size > 1_000
    assert "ace_checks_per_cycle" in r.stdout


def test_learned_drive_without_a_model_is_a_clear_error(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "pipelines.drive",
        "experiment=mlnav",
        "heuristic.model_path=/nope.onnx",
        f"out_dir={tmp_path}",
        *SMALL,
    ]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert "pipelines.export" in r.stderr and "Traceback" not in r.stderr
