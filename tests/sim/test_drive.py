"""`python -m pipelines.drive`: one small drive per variant family and on a DEM, picture and
metrics."""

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


def write_geotiff_hills(path: Path, nodata_corner: bool = False) -> None:
    """A 30 m × 30 m north-up GeoTIFF at 0.5 m/pixel in the Mars equidistant cylindrical CRS,
    heights as on Mars: gentle hills (±0.6 m over 25-30 m wavelengths) about -4450 m, and a
    2 m pillar 2.5-3.5 m from its south and west edges (inside drive.edge_margin_m, so never
    under a drawn start). ``nodata_corner``: its north-east 2 m × 2 m corner is no-data."""
    import numpy as np

    from tests.terrain.test_dem import MARS_EQC, _write_geotiff

    n, res = 60, 0.5
    y, x = (np.mgrid[0:n, 0:n] + 0.5) * res  # cell centres, rows growing north
    height = -4450.0 + 0.6 * np.sin(x / 4) * np.cos(y / 5) + 0.02 * x
    height[5:7, 5:7] += 2.0  # the pillar: x, y in [2.5, 3.5) m
    if nodata_corner:
        height[-4:, -4:] = -32767.0
    _write_geotiff(path, height.astype(np.float32), res=res, crs=MARS_EQC, nodata=-32767.0)


DEM_SMALL = [
    "experiment=baseline",
    "terrain=dem",
    "terrain.target_resolution=0.1",  # as the test scale's synthetic maps
    "terrain.rocks.k=0.03",
    "drive.min_distance_m=8",
    "drive.max_distance_m=10",
    "drive.edge_margin_m=5",
    "sim.max_cycles=14",
]


def test_drive_on_a_geotiff_dem(tmp_path):
    dem = tmp_path / "hills.tif"
    write_geotiff_hills(dem)
    out = tmp_path / "drives"
    cmd = [sys.executable, "-m", "pipelines.drive", *DEM_SMALL, f"terrain.path={dem}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(
        [*cmd, f"out_dir={out}"], cwd=ROOT, capture_output=True, text=True, timeout=600, env=env
    )
    assert r.returncode == 0, r.stderr[-2000:]
    m = json.loads((out / "baseline_dem_3.json").read_text())
    assert m["outcome"] in {"success", "no_path", "timeout_cycles", "timeout_distance"}
    assert m["safety_violations"] == 0 and m["cycles"] > 0
    assert m["terrain"]["terrain_class"] == "dem:hills" and m["terrain"]["k"] == 0.03
    # the sampled pair lies on the DEM (its local frame: 0-30 m from the south-west corner)
    assert all(5 <= v <= 25 for v in [*m["start"][:2], *m["goal"]])
    assert (out / "baseline_dem_3.png").stat().st_size > 20_000
    assert "dem:hills" in r.stdout and "ace_checks_per_cycle" in r.stdout


def test_bad_dem_input_or_start_is_a_clear_error_and_writes_nothing(tmp_path):
    dem, holed = tmp_path / "hills.tif", tmp_path / "holed.tif"
    write_geotiff_hills(dem)
    write_geotiff_hills(holed, nodata_corner=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cases = [
        ([f"terrain.path={tmp_path / 'nope.tif'}"], "does not exist"),
        ([f"terrain.path={dem}", "terrain.crop=[20,20,20,20]"], "leaves the DEM"),
        ([f"terrain.path={dem}", "terrain.window=[0,0,10,10]"], "leaves the DEM"),
        ([f"terrain.path={holed}"], "no-data cells"),
        # astride the pillar, the whole rover on the map
        (
            [f"terrain.path={dem}", "drive.start=[3.0,3.0,0.0]", "drive.goal=[10,10]"],
            "cannot stand there",
        ),
        ([f"terrain.path={dem}", "drive.start=[40,5,0]", "drive.goal=[10,10]"], "off the terrain"),
    ]
    for i, (bad, hint) in enumerate(cases):
        out = tmp_path / f"drives{i}"
        cmd = [sys.executable, "-m", "pipelines.drive", *DEM_SMALL, *bad, f"out_dir={out}"]
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
        assert r.returncode == 2 and hint in r.stderr, (bad, r.stderr[-2000:])
        assert "Traceback" not in r.stderr
        assert not out.exists()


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


def test_cycle_benchmark_times_every_part_of_the_closed_loop_cycle(tmp_path, monkeypatch):
    """``bench_cycle.py``: every cycle of its drives carries the global planner's time beside
    the local planner's parts, and the whole cycle is their sum."""
    import json
    import sys

    from benchmarks import bench_cycle

    out = tmp_path / "cycle.json"
    argv = ["bench_cycle.py", "--scale", "test", "--experiment", "baseline_dagger"]
    monkeypatch.setattr(sys, "argv", [*argv, "--terrains", "1", "--json", str(out)])
    bench_cycle.main()
    figures = json.loads(out.read_text())
    assert figures["drives"] >= 1 and figures["model"] == "-"
    assert figures["global_ms_median"] > 0 and figures["ace_search_ms_median"] > 0
    # each cycle is the local planner's total (>= its ACE search) plus the global planner's
    whole = figures["cycle_ms_median"]
    assert whole >= max(figures["global_ms_median"], figures["ace_search_ms_median"])
    assert figures["cycle_ms_p95"] >= whole


def test_a_learned_variant_records_the_heuristic_file_it_plans_with(tmp_path):
    from mlnav.io import file_sha256
    from mlnav.sim.drive import model_provenance

    onnx = tmp_path / "h.onnx"
    onnx.write_bytes(b"weights")
    learned = {"heuristic": {"kind": "learned", "model_path": str(onnx)}}
    assert model_provenance(learned) == {"model_path": str(onnx), "model_sha256": file_sha256(onnx)}
    assert model_provenance({"heuristic": {"kind": "oracle"}}) == {}
