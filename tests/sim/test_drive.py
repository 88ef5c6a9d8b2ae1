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


def test_starts_pass_ace_on_the_first_perceived_map():
    """A start must pass ACE where the rover first sees it (its own trial's noise stream), and
    a refused start is redrawn; a terrain where none is accepted is a NoStartError."""
    import numpy as np

    from mlnav.ace.ace import Ace, AceParams
    from mlnav.ace.rover import load_rover
    from mlnav.grid import Grid
    from mlnav.perception import PerceptionConfig
    from mlnav.sim.closed_loop import SimParams, first_map
    from mlnav.sim.drive import NoStartError, passes_on_first_map, sample_start_goal
    from tests.conftest import rough_terrain

    truth = Grid(rough_terrain(np.random.default_rng(3), (400, 400), n_rocks=60), 0.05)
    ace = Ace(load_rover(), AceParams(), truth.resolution)
    perception, params = PerceptionConfig(), SimParams()
    trial_rng = np.random.default_rng(11)
    accept = passes_on_first_map(truth, ace, perception, params, trial_rng)
    seen = []

    def recording(start):
        ok = accept(start)
        seen.append(ok)
        return ok

    start, _ = sample_start_goal(truth, ace, np.random.default_rng(0), 6, 8, 5.0, recording)
    assert seen[-1] and all(not ok for ok in seen[:-1])
    # The check read the map the trial will plan its first cycle on, drawn from the trial's
    # stream without consuming it.
    m = first_map(truth, start, perception, trial_rng, params)
    assert ace.poses(m, start.as_array()[None]).passed[0]
    with pytest.raises(NoStartError):
        sample_start_goal(truth, ace, np.random.default_rng(0), 6, 8, 5.0, lambda s: False)
