"""An unreadable shard is named, with the command that regenerates it, when the data opens."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mlnav.data import schema
from mlnav.data.datamodule import AceMapDataModule
from mlnav.data.generate import make_dataset

ROOT = Path(__file__).resolve().parents[2]


def test_a_truncated_shard_is_named_with_the_fix_and_the_rerun_rewrites_it(tmp_path):
    out = tmp_path / "dataset"
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("make_dataset", overrides=["scale=test", f"dataset.out_dir={out}"])
    cfg = OmegaConf.to_container(cfg, resolve=True)
    make_dataset(cfg, progress=False)
    shards = schema.list_shards(out)
    good = tmp_path / "good.h5"
    for bad in (shards[0], shards[-1]):  # the first is also read for the dataset's config
        shutil.copy(bad, good)
        bad.write_bytes(good.read_bytes()[: good.stat().st_size // 2])  # a cut-off copy
        with pytest.raises(ValueError, match="make_dataset") as err:
            dm = AceMapDataModule(out, augment=False)
            dm.setup("fit")
        message = str(err.value)
        assert str(bad) in message and "delete it" in message and "dvc repro dataset" in message
        shutil.copy(good, bad)
    # The fix the message gives: delete the shard and rerun; only that shard is generated.
    victim = shards[-1]
    n_victim = schema.check_shard(victim)["n_samples"]
    victim.unlink()
    assert make_dataset(cfg, progress=False)["pairs_generated_this_run"] == n_victim
    dm = AceMapDataModule(out, augment=False)
    dm.setup("fit")
    assert len(dm.train_set) + len(dm.val_set) == cfg["dataset"]["n_pairs"]
