"""HDF5 layout of the ACE-map dataset: one place that names every dataset and attribute.

A dataset directory holds ``index.json`` (written last) and shards ``<split>/shard-NNNNN.h5``.
Each shard, N samples of a rover-centric crop of C × C cells:

=====================  ==================  ===============================================
dataset                shape, dtype        meaning
=====================  ==================  ===============================================
``height``             (N, C, C) float32   perceived height minus the true ground height
                                           under the rover (m); NaN = unknown
``known``              (N, C, C) uint8     1 where the rover measured a height
``ceiling``            (N, C, C) float32   upper bound on the height of occluded cells,
                                           relative like ``height``; NaN elsewhere
``variance``           (N, C, C) float32   variance of a measured height (m²), which ACE
                                           reads as its noise margin; NaN elsewhere
``fail``               (N, 8, C, C) uint8  label: 1 where ACE fails at heading channel k
``ace_cost``           (N, 8, C, C) f16    ACE cost where it passes, +inf where it fails
``meta/<field>``       (N,) …              per-sample metadata (``META_FIELDS``)
=====================  ==================  ===============================================

Row r of a crop lies north of row r - 1 (docs/concepts.md, Conventions); heading channel k faces
k·45° CCW from east. Shard attributes (``SHARD_ATTRS``) carry the resolution, heading convention,
rover and full Hydra configs, code version and a ``complete`` flag set as the last write.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mlnav.grid import HEADING_CONVENTION  # noqa: F401  (re-exported: schema attribute)

SCHEMA_VERSION = 2
INDEX_FILE = "index.json"
SPLITS = ("train", "val")
TERRAIN_CLASSES = ("benign", "complex")

META_FIELDS: dict[str, str] = {
    "terrain_index": "i4",
    "terrain_seed": "u8",
    "sample_index": "i4",  # index of the sample within its terrain
    "sample_seed": "u8",
    "terrain_class": "u1",  # index into TERRAIN_CLASSES
    "slope_deg": "f4",
    "slope_azimuth_deg": "f4",
    "k": "f4",
    "rms_height_m": "f4",
    "pose_x": "f8",  # world frame of the terrain (m)
    "pose_y": "f8",
    "pose_psi": "f8",  # rad
    "z_ref": "f4",  # true ground height under the rover, subtracted from `height`
    "pose_safe": "u1",  # 1 if ACE passed at the rover's own pose on the true terrain
    "known_fraction": "f4",
    "fail_fraction": "f4",
}

SHARD_ATTRS = (
    "schema_version",
    "resolution",
    "crop_size",
    "n_headings",
    "heading_convention",
    "rover_config",
    "config",
    "config_hash",
    "code_version",
    "split",
    "n_samples",
    "complete",
)


@dataclass
class Sample:
    """One dataset pair (arrays for a single crop) with its metadata."""

    height: np.ndarray  # (C, C) float32
    ceiling: np.ndarray  # (C, C) float32
    variance: np.ndarray  # (C, C) float32
    fail: np.ndarray  # (8, C, C) bool
    ace_cost: np.ndarray  # (8, C, C) float
    meta: dict[str, Any]


def write_shard(
    path: Path, samples: list[Sample], attrs: Mapping[str, Any], compression: str
) -> None:
    """Write ``samples`` to ``path`` atomically: a temp file in the same folder, then rename.

    A reader never sees a partial shard under its final name; ``complete`` is set last.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    n = len(samples)
    c = samples[0].height.shape[-1] if n else 0
    comp = {"compression": compression} if compression else {}
    if compression == "gzip":
        comp.update(compression_opts=4, shuffle=True)
    try:
        with h5py.File(tmp, "w") as f:
            height = np.stack([s.height for s in samples]).astype(np.float32)
            f.create_dataset("height", data=height, chunks=(1, c, c), **comp)
            f.create_dataset(
                "known", data=np.isfinite(height).astype(np.uint8), chunks=(1, c, c), **comp
            )
            f.create_dataset(
                "ceiling",
                data=np.stack([s.ceiling for s in samples]).astype(np.float32),
                chunks=(1, c, c),
                **comp,
            )
            f.create_dataset(
                "variance",
                data=np.stack([s.variance for s in samples]).astype(np.float32),
                chunks=(1, c, c),
                **comp,
            )
            f.create_dataset(
                "fail",
                data=np.stack([s.fail for s in samples]).astype(np.uint8),
                chunks=(1, 8, c, c),
                **comp,
            )
            f.create_dataset(
                "ace_cost",
                data=np.stack([s.ace_cost for s in samples]).astype(np.float16),
                chunks=(1, 8, c, c),
                **comp,
            )
            meta = f.create_group("meta")
            for name, dtype in META_FIELDS.items():
                meta.create_dataset(name, data=np.array([s.meta[name] for s in samples], dtype))
            for key, value in attrs.items():
                f.attrs[key] = value
            f.attrs["n_samples"] = n
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["complete"] = True
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


SHARD_DATASETS = ("height", "known", "ceiling", "variance", "fail", "ace_cost")


def check_shard(path: Path) -> dict[str, Any]:
    """The attributes of a finished shard, once it is known to be readable: the file opens, is
    ``complete``, and every dataset holds ``n_samples`` samples whose last one reads back (a
    truncated or half-copied file fails here, not in the middle of training). Otherwise a
    ValueError naming the file and the command that regenerates it."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            attrs = dict(f.attrs)
            n = int(attrs.get("n_samples", -1))
            problem = None if attrs.get("complete") and n >= 1 else "not marked complete"
            for name in SHARD_DATASETS if problem is None else ():
                if f[name].shape[0] != n:
                    problem = f"{name} holds {f[name].shape[0]} samples, not {n}"
                    break
                f[name][n - 1]
    except (OSError, KeyError, RuntimeError) as e:
        problem = " ".join(str(e).split())
    if problem is not None:
        raise ValueError(
            f"dataset shard {path} cannot be read ({problem}): delete it and rerun the command "
            f"that made the dataset, `python -m pipelines.make_dataset "
            f"dataset.out_dir={path.parent.parent} ...` (or `dvc repro dataset`); it keeps the "
            "finished shards and regenerates the missing ones"
        )
    return attrs


def shard_config_hash(path: Path) -> str | None:
    """The ``config_hash`` a shard was written with (None if unreadable)."""
    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("config_hash")
    except OSError:
        return None


def shard_is_complete(path: Path, expected_samples: int, config_hash: str) -> bool:
    """True if ``path`` is a finished shard of this config with the expected sample count.

    Raises ValueError if it was made with another config: mixing shards of two configs would
    be silent corruption.
    """
    return h5_is_complete(
        path,
        expected_samples,
        "config_hash",
        config_hash,
        fix="was generated with another dataset config; delete its directory, set "
        "dataset.out_dir to a new folder, or pass dataset.on_config_change=restart to "
        "discard its shards",
    )


def h5_is_complete(
    path: Path, expected_samples: int, hash_attr: str, expected_hash: str, fix: str
) -> bool:
    """True if the HDF5 file ``path`` is finished (``complete`` attribute, written last) with
    ``n_samples == expected_samples``; False if it is missing or unreadable (rebuild it).
    ValueError naming ``fix`` if its ``hash_attr`` attribute is not ``expected_hash``: the file
    belongs to another run, and overwriting or mixing it would be silent corruption."""
    try:
        with h5py.File(path, "r") as f:
            attrs = dict(f.attrs)
    except OSError:
        return False
    if attrs.get(hash_attr) != expected_hash:
        raise ValueError(f"{path} {fix} ({hash_attr} {attrs.get(hash_attr)} != {expected_hash})")
    return bool(attrs.get("complete")) and int(attrs.get("n_samples", -1)) == expected_samples


def list_shards(root: Path, split: str | None = None) -> list[Path]:
    """Shard files of a dataset directory (one split or all), sorted."""
    root = Path(root)
    splits = [split] if split else list(SPLITS)
    return sorted(p for s in splits for p in (root / s).glob("shard-*.h5"))


def read_index(root: Path) -> dict[str, Any]:
    """The dataset's ``index.json``; a clear error if the dataset is missing or unfinished."""
    path = Path(root) / INDEX_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"no dataset at {root}: {INDEX_FILE} is missing (generation not run or not "
            "finished); run `python -m pipelines.make_dataset` (it resumes where it stopped)"
        )
    return json.loads(path.read_text())
