"""Torch side of the ACE-map dataset: a lazy HDF5 ``Dataset`` and a Lightning ``DataModule``.

Each worker process opens the shards itself on first use (an h5py handle must not cross a
fork). A sample is ``(x, y, mask)``:

- ``x`` (3, C, C) float32: normalized relative height (or ceiling where occluded), known
  and occluded masks (:class:`~mlnav.heuristic_contract.InputNormalization`);
- ``y`` (8, C, C) float32: 1 where ACE fails at heading channel k;
- ``mask`` (8, C, C) bool: cells whose ACE footprint at heading k lies inside the crop. The
  rest fail trivially (the crop ends under the rover's windows): no pose of the path tree is
  there, so loss and metrics ignore them rather than reward learning the crop's edge.

Training may draw a random ``train_crop`` × ``train_crop`` window of each sample instead of
the whole crop (the networks are fully convolutional): a 160-cell window costs a quarter of
the compute, which is what makes paper-scale data trainable on a CPU. The window's mask
keeps only cells whose footprint lies inside the window too, so every label the loss sees
is decided by input the network sees. Validation always uses the whole crop.

Windows leave a train/test-resolution gap (FixRes, Touvron et al. 2019): a net trained on
windows meets other statistics on the whole crop (a larger unknown periphery, zero padding
far from the labelled cells). ``full_crop_epochs`` closes it in the same run: the last N
epochs train on whole crops, FixRes's own fix.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import h5py
import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from mlnav.data import schema
from mlnav.data.augment import transform_labels, transform_pair
from mlnav.heuristic_contract import InputNormalization


def dataset_ace(rover_cfg: dict[str, Any], ace_cfg: dict[str, Any] | None, resolution: float):
    """The :class:`~mlnav.ace.ace.Ace` that labelled a dataset, from its stored configs."""
    from mlnav.ace.ace import Ace, AceParams
    from mlnav.ace.rover import rover_from_config

    return Ace(rover_from_config(rover_cfg), AceParams.from_config(ace_cfg), resolution)


def footprint_mask(
    rover_cfg: dict[str, Any], ace_cfg: dict[str, Any] | None, resolution: float, crop: int
) -> np.ndarray:
    """(8, crop, crop) bool: poses whose ACE windows all lie on a crop of this size."""
    ace = dataset_ace(rover_cfg, ace_cfg, resolution)
    mask = np.zeros((8, crop, crop), bool)
    for k in range(8):
        r0, r1, c0, c1 = ace.interior(k, crop, crop)
        mask[k, r0:r1, c0:c1] = True
    return mask


def spread_indices(n_total: int, n: int) -> list[int]:
    """Up to ``n`` distinct indices of ``range(n_total)``, evenly spread over it (shards run
    terrain by terrain, so the first samples are a few terrains only)."""
    if n_total <= 0:
        return []
    return np.unique(np.linspace(0, n_total - 1, min(n, n_total)).round().astype(int)).tolist()


# Training windows are multiples of the encoders' output stride (2**depth at input_stride 2).
WINDOW_MULTIPLE = 32


def training_window_mask(
    train_crop: int,
    crop_size: int,
    rover_cfg: dict[str, Any],
    ace_cfg: dict[str, Any] | None,
    resolution: float,
) -> np.ndarray:
    """The label mask of a ``train_crop``² training window of a ``crop_size``² crop, or
    ValueError naming the fix: the window must be a multiple of ``WINDOW_MULTIPLE`` inside the
    crop and large enough to hold poses whose ACE windows lie on it."""
    tc = int(train_crop)
    if not (0 < tc < crop_size and tc % WINDOW_MULTIPLE == 0):
        raise ValueError(
            f"data.train_crop={train_crop} does not fit this dataset's "
            f"{crop_size}-cell crop: use a multiple of {WINDOW_MULTIPLE} below "
            f"{crop_size} (e.g. data.train_crop=160), or null for whole crops"
        )
    mask = footprint_mask(rover_cfg, ace_cfg, resolution, tc)
    if not mask.any():
        raise ValueError(
            f"data.train_crop={tc} cells is smaller than the rover's ACE footprint: "
            "no label would be trained; use a larger window"
        )
    return mask


class AceMapDataset(Dataset):
    """Samples of one split of a dataset directory, read lazily from its HDF5 shards."""

    def __init__(
        self,
        root: str | Path,
        split: str,
        normalization: InputNormalization,
        mask: np.ndarray,
        augment: bool = False,
        limit: int | None = None,
        window_mask: np.ndarray | None = None,
    ):
        """``window_mask`` (8, W, W): the footprint mask of a W-cell window; given, every
        sample is a random W × W window of the crop (training sub-crops)."""
        self._files: dict[int, h5py.File] = {}  # first: __del__ closes them even if init fails
        self._pid = os.getpid()
        self.root = Path(root)
        self.split = split
        self.normalization = normalization
        self.mask = mask
        self.augment = augment
        self.window_mask = window_mask
        self.shards = schema.list_shards(self.root, split)
        if not self.shards:
            raise FileNotFoundError(
                f"no {split} shards under {self.root}; generate the dataset first: "
                "python -m pipelines.make_dataset"
            )
        self.index: list[tuple[int, int]] = []
        for s, path in enumerate(self.shards):
            n = int(schema.check_shard(path)["n_samples"])  # a clear error if unreadable
            self.index += [(s, i) for i in range(n)]
        if limit is not None:
            self.index = self.index[:limit]

    def __len__(self) -> int:
        return len(self.index)

    def _file(self, s: int) -> h5py.File:
        """Shard ``s``, opened once per process."""
        if os.getpid() != self._pid:  # forked into a worker: never reuse the parent's handles
            self._files, self._pid = {}, os.getpid()
        if s not in self._files:
            self._files[s] = h5py.File(self.shards[s], "r")
        return self._files[s]

    def read(self, idx: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Raw (height (C, C), ceiling (C, C), fail (8, C, C) bool) of sample ``idx``."""
        s, i = self.index[idx]
        f = self._file(s)
        return f["height"][i], f["ceiling"][i], f["fail"][i].astype(bool)

    def __getitem__(self, idx: int) -> tuple[torch.Tensor, ...]:
        height, ceiling, fail = self.read(idx)
        mask = self.mask
        if self.window_mask is not None:
            # Window first, then the symmetry: half the pixels to transform. The window's
            # footprint mask, like the crop's, maps onto itself under the square's symmetries.
            w = self.window_mask.shape[-1]
            r0, c0 = (int(v) for v in torch.randint(0, height.shape[-1] - w + 1, (2,)))
            win = np.s_[..., r0 : r0 + w, c0 : c0 + w]
            height, ceiling, fail = height[win], ceiling[win], fail[win]
            mask = mask[win] & self.window_mask
        x = self.normalization.apply(height, ceiling)
        y = fail.astype(np.float32)
        if self.augment:
            # One of the square's 8 symmetries, drawn from torch's RNG: Lightning seeds it per
            # worker, so a seeded run repeats its augmentations.
            g = int(torch.randint(0, 8, (1,)))
            rot, flip = g % 4, g >= 4
            x, y = transform_pair(x, y, rot90=rot, flip_ns=flip)
            mask = transform_labels(mask, rot90=rot, flip_ns=flip)
        return torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(mask)

    def __del__(self) -> None:
        for f in self._files.values():
            try:
                f.close()
            except Exception:  # noqa: BLE001 - interpreter shutdown
                pass


class AceMapDataModule(L.LightningDataModule):
    """Train/val loaders over a dataset directory made by ``pipelines.make_dataset``."""

    def __init__(
        self,
        root: str | Path,
        batch_size: int = 8,
        num_workers: int = 0,
        augment: bool = True,
        normalization: InputNormalization | None = None,
        limit_train: int | None = None,
        limit_val: int | None = None,
        train_crop: int | None = None,
        full_crop_from_epoch: int | None = None,
        val_subset: int | None = None,
    ):
        """``full_crop_from_epoch``: with ``train_crop``, epochs from this one on (0-based)
        train on whole crops (the trainer must reload its loaders every epoch).
        ``val_subset``: the per-epoch validation (``val_dataloader``) reads only this many
        pairs, spread evenly over the split; :meth:`whole_val_dataloader` reads all."""
        super().__init__()
        self.root = Path(root)
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.augment = augment
        self.normalization = normalization or InputNormalization()
        self.limit_train, self.limit_val = limit_train, limit_val
        index = schema.read_index(self.root)
        self.dataset_hash: str = index["config_hash"]
        # The version of ACE whose labels the dataset holds (0: from before ACE had one).
        self.ace_version: int = int(index.get("ace_version", 0))
        self.resolution: float = float(index["resolution"])
        self.crop_size: int = int(index["crop_size"])
        config = json.loads(schema.check_shard(schema.list_shards(self.root)[0])["config"])
        self.label_mask = footprint_mask(
            config["rover"], config.get("ace"), self.resolution, self.crop_size
        )
        self.window_mask: np.ndarray | None = None
        if train_crop is not None and int(train_crop) != self.crop_size:
            self.window_mask = training_window_mask(
                train_crop, self.crop_size, config["rover"], config.get("ace"), self.resolution
            )
        if full_crop_from_epoch is not None and self.window_mask is None:
            raise ValueError(
                "whole-crop epochs need training windows first: set data.train_crop "
                "(e.g. 160), or data.full_crop_epochs=0"
            )
        self.full_crop_from_epoch = full_crop_from_epoch
        # The ACE that labelled this dataset (its rover and parameters).
        self.ace = dataset_ace(config["rover"], config.get("ace"), self.resolution)
        if val_subset is not None and int(val_subset) < 1:
            raise ValueError(
                f"data.val_subset must be a positive number of validation pairs, got "
                f"{val_subset}; e.g. 160, or null to validate on the whole split every epoch"
            )
        self.val_subset = None if val_subset is None else int(val_subset)
        self.train_set: AceMapDataset | None = None
        self.full_train_set: AceMapDataset | None = None
        self.val_set: AceMapDataset | None = None

    def _train_split(self, window_mask: np.ndarray | None) -> AceMapDataset:
        return AceMapDataset(
            self.root,
            "train",
            self.normalization,
            self.label_mask,
            self.augment,
            self.limit_train,
            window_mask=window_mask,
        )

    def setup(self, stage: str | None = None) -> None:
        self.train_set = self._train_split(self.window_mask)
        if self.full_crop_from_epoch is not None:
            self.full_train_set = self._train_split(None)
        self.val_set = AceMapDataset(
            self.root, "val", self.normalization, self.label_mask, False, self.limit_val
        )

    def fail_fraction(self, max_samples: int = 256) -> float:
        """Share of failing labels inside the footprint mask, over up to ``max_samples``
        training samples spread evenly over the split (its shards run terrain by terrain, and
        terrains differ: the first samples alone would stand for a few terrains only)."""
        ds = self.train_set or AceMapDataset(
            self.root, "train", self.normalization, self.label_mask
        )
        picks = spread_indices(len(ds), max_samples)
        fails = sum(float(ds.read(i)[2][self.label_mask].mean()) for i in picks)
        return fails / max(len(picks), 1)

    def whole_crop_loader(self, n_samples: int = 256) -> DataLoader:
        """Up to ``n_samples`` unaugmented whole training crops, spread evenly over the split:
        what :class:`~mlnav.models.lightning_module.WholeCropBatchNorm` re-estimates the
        BatchNorm statistics on."""
        ds = AceMapDataset(self.root, "train", self.normalization, self.label_mask)
        picks = spread_indices(len(ds), n_samples)
        return DataLoader(torch.utils.data.Subset(ds, picks), batch_size=self.batch_size)

    def _loader(self, ds: Dataset, shuffle: bool) -> DataLoader:
        return DataLoader(
            ds,
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            pin_memory=False,
        )

    def train_dataloader(self) -> DataLoader:
        assert self.train_set is not None
        # Called again at every epoch's start when the trainer reloads (whole-crop epochs);
        # a resumed run has its epoch restored by then.
        epoch = self.trainer.current_epoch if self.trainer is not None else 0
        if self.full_train_set is not None and epoch >= self.full_crop_from_epoch:
            return self._loader(self.full_train_set, shuffle=True)
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        """The per-epoch validation: the whole split, or ``val_subset`` pairs spread over it
        (its shards run terrain by terrain: the first pairs of the split are a few terrains
        only, whose accuracy is not the split's)."""
        assert self.val_set is not None
        if self.val_subset is None:
            return self.whole_val_dataloader()
        picks = spread_indices(len(self.val_set), self.val_subset)
        return self._loader(torch.utils.data.Subset(self.val_set, picks), shuffle=False)

    def whole_val_dataloader(self) -> DataLoader:
        """Every validation pair, in order: the final figures (``metrics.json``)."""
        assert self.val_set is not None
        return self._loader(self.val_set, shuffle=False)


def spread_val_crops(dataset_dir: str | Path, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` (height, ceiling) validation crops of the dataset, spread over its split (all of
    them if it holds fewer): what latency is timed on where the cost depends on the terrain."""
    dm = AceMapDataModule(dataset_dir, augment=False)
    dm.setup("validate")
    return [dm.val_set.read(i)[:2] for i in spread_indices(len(dm.val_set), n)]
