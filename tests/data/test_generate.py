"""ACE-map dataset: schema, splits, reproducibility, resume after a kill, bad input."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mlnav.ace import ACE_VERSION
from mlnav.ace.ace import Ace, AceParams
from mlnav.ace.rover import rover_from_config
from mlnav.data import schema
from mlnav.data.generate import (
    DatasetSpec,
    make_dataset,
    plan_dataset,
)
from mlnav.grid import Grid
from mlnav.report.dataset import plot_samples, summarize

ROOT = Path(__file__).resolve().parents[2]
CONF = str(ROOT / "conf")


def scale_test_config(out_dir: Path, *overrides: str):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(
            "make_dataset", overrides=["scale=test", f"dataset.out_dir={out_dir}", *overrides]
        )
    return OmegaConf.to_container(cfg, resolve=True)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "dataset"
    cfg = scale_test_config(out)
    index = make_dataset(cfg, progress=False)
    return out, cfg, index


def test_schema_and_counts(dataset):
    out, cfg, index = dataset
    spec = cfg["dataset"]
    assert index["n_pairs"] == spec["n_pairs"] == 8
    assert index["ace_version"] == ACE_VERSION  # the labels' ACE, carried to the network
    assert index["splits"]["val"]["n_pairs"] == spec["n_val_pairs"] == 2
    assert index["splits"]["train"]["n_pairs"] == 6
    shards = schema.list_shards(out)
    assert shards and all(p.suffix == ".h5" for p in shards)
    c = spec["crop_size"]
    total = 0
    for path in shards:
        with h5py.File(path, "r") as f:
            n = f.attrs["n_samples"]
            total += n
            assert f.attrs["complete"]
            for key in (
                "resolution",
                "heading_convention",
                "rover_config",
                "config",
                "code_version",
            ):
                assert key in f.attrs
            assert f.attrs["resolution"] == pytest.approx(0.1)
            assert f["height"].shape == (n, c, c) and f["height"].dtype == np.float32
            assert f["fail"].shape == (n, 8, c, c) and f["fail"].dtype == np.uint8
            assert f["ace_cost"].shape == (n, 8, c, c)
            assert f["known"].shape == (n, c, c)
            assert f["height"].chunks == (1, c, c) and f["height"].compression == "lzf"
            for name in schema.META_FIELDS:
                assert f[f"meta/{name}"].shape == (n,)
            # known mask matches NaNs; cost is finite exactly where ACE passes
            np.testing.assert_array_equal(f["known"][:], np.isfinite(f["height"][:]))
            fail = f["fail"][:].astype(bool)
            cost = f["ace_cost"][:]
            assert np.isinf(cost[fail]).all() and np.isfinite(cost[~fail]).all()
            assert 0.0 < fail.mean() < 1.0
    assert total == 8


def test_splits_are_disjoint_by_terrain(dataset):
    out, _, index = dataset
    seen = {}
    for split in schema.SPLITS:
        for path in schema.list_shards(out, split):
            with h5py.File(path, "r") as f:
                for t in f["meta/terrain_index"][:]:
                    seen.setdefault(int(t), set()).add(split)
    assert all(len(s) == 1 for s in seen.values())
    assert set(index["splits"]["train"]["terrain_seeds"]).isdisjoint(
        index["splits"]["val"]["terrain_seeds"]
    )


def test_labels_are_ace_on_the_stored_map(dataset):
    """Recomputing ACE on the stored (relative) heights and ceilings gives the stored labels:
    ACE is invariant to a constant height offset."""
    out, cfg, _ = dataset
    ace = Ace(rover_from_config(cfg["rover"]), AceParams.from_config(cfg["ace"]), 0.1)
    with h5py.File(schema.list_shards(out)[0], "r") as f:
        for i in range(f["height"].shape[0]):
            layers = {"ceiling": f["ceiling"][i], "variance": f["variance"][i]}
            grid = Grid(f["height"][i], 0.1, layers=layers)
            amap = ace.map(grid, bounds=False)
            np.testing.assert_array_equal(amap.fail, f["fail"][i].astype(bool))
            # the rover stands where ACE passes on the true terrain
            assert f["meta/pose_safe"][i] == 1


def test_reproducible_and_independent_of_workers(dataset, tmp_path):
    out, _, _ = dataset
    again = tmp_path / "again"
    make_dataset(scale_test_config(again, "dataset.workers=2"), progress=False)
    for a, b in zip(schema.list_shards(out), schema.list_shards(again), strict=True):
        with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
            for key in ("height", "fail", "ace_cost", "meta/terrain_seed", "meta/pose_x"):
                np.testing.assert_array_equal(fa[key][:], fb[key][:], err_msg=key)


def test_resume_after_kill_redoes_only_missing_shards(tmp_path):
    out = tmp_path / "ds"
    cfg = scale_test_config(out)
    make_dataset(cfg, progress=False)
    shards = schema.list_shards(out)
    mtimes = {p: p.stat().st_mtime_ns for p in shards}
    # A kill leaves: one shard never written, a temp file of the one in progress, and the
    # index not yet (re)written.
    victim = shards[1]
    victim.unlink()
    (victim.parent / (victim.name + ".tmp-12345")).write_bytes(b"partial")
    (out / schema.INDEX_FILE).unlink()
    index = make_dataset(cfg, progress=False)
    assert index["pairs_generated_this_run"] == 2  # one shard of 2 pairs
    assert victim.exists() and not list(out.glob("*/*.tmp-*"))
    for p, t in mtimes.items():
        if p != victim:
            assert p.stat().st_mtime_ns == t, f"{p} was regenerated"
    # A corrupt file under a final name (e.g. disk error) is regenerated, not trusted.
    shards[0].write_bytes(b"not hdf5")
    assert make_dataset(cfg, progress=False)["pairs_generated_this_run"] == 2


def test_other_config_in_same_dir_is_refused(tmp_path):
    out = tmp_path / "ds"
    make_dataset(scale_test_config(out), progress=False)
    with pytest.raises(
        ValueError, match="another dataset config.*dataset.on_config_change=restart"
    ):
        make_dataset(scale_test_config(out, "terrain=benign"), progress=False)


def test_paper_plan_has_exact_split_sizes():
    spec = DatasetSpec(n_terrains=1500, n_pairs=12000, n_val_pairs=2500, pairs_per_shard=96)
    shards = plan_dataset(spec)
    per_split = {s: sum(j.n_pairs for j in shards if j.split == s) for s in schema.SPLITS}
    assert per_split == {"train": 9500, "val": 2500}
    terrains = [t.index for s in shards for t in s.terrains]
    assert sorted(terrains) == list(range(1500))  # each terrain once, in one split only
    assert len({t.seed for s in shards for t in s.terrains}) == 1500


@pytest.mark.parametrize(
    "override, message",
    [
        ("dataset.crop_size=100", "crop_size=160"),
        ("dataset.n_val_pairs=8", "n_val_pairs"),
        ("dataset.n_pairs=3", "at least one pair"),
        ("dataset.compression=zip", "compression"),
        ("+dataset.shards=3", r"unknown key\(s\) dataset.shards"),
        ("dataset.edge_margin_m=13", "edge_margin_m"),
    ],
)
def test_bad_dataset_config_is_a_clear_error(tmp_path, override, message):
    with pytest.raises(ValueError, match=message):
        make_dataset(scale_test_config(tmp_path / "ds", override), progress=False)
    assert not schema.list_shards(tmp_path / "ds")


def test_summary_and_picture(dataset, tmp_path):
    out, _, _ = dataset
    s = summarize(out)
    assert s["splits"]["train"]["pairs"] == 6 and s["splits"]["val"]["pairs"] == 2
    assert len(s["splits"]["train"]["pass_rate_per_heading"]) == 8
    png = plot_samples(out, tmp_path / "samples.png", n=2)
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_runs_and_bad_input_exits_2(tmp_path):
    env = {**os.environ, "HYDRA_FULL_ERROR": "0"}
    cmd = [
        sys.executable,
        "-m",
        "pipelines.make_dataset",
        "scale=test",
        f"dataset.out_dir={tmp_path / 'ds'}",
    ]
    ok = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert "pairs in" in ok.stdout and (tmp_path / "ds" / "index.json").is_file()
    bad = subprocess.run(
        cmd + ["dataset.crop_size=64"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert bad.returncode == 2
    assert "crop_size" in bad.stderr and "Traceback" not in bad.stderr
    summary = subprocess.run(
        [sys.executable, "-m", "mlnav.report.dataset", str(tmp_path / "nope")],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert summary.returncode == 2 and "make_dataset" in summary.stderr
