"""Training stage on the test-scale dataset: outputs, resume, determinism, comparison."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mlnav.ace import ACE_VERSION
from mlnav.data.datamodule import AceMapDataModule
from mlnav.data.generate import make_dataset

ROOT = Path(__file__).resolve().parents[2]
CONF = str(ROOT / "conf")
TINY = {
    "unet": ["model.kwargs.base_channels=4", "model.kwargs.depth=2"],
}


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "dataset"
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("make_dataset", overrides=["scale=test", f"dataset.out_dir={out}"])
    make_dataset(OmegaConf.to_container(cfg, resolve=True), progress=False)
    return out


def train_cfg(dataset_dir, out_dir, model="unet", *extra):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[
                f"model={model}",
                "scale=test",
                f"data.dir={dataset_dir}",
                f"out_dir={out_dir}",
                *TINY.get(model, []),
                *extra,
            ],
        )
    return OmegaConf.to_container(cfg, resolve=True)


def test_datamodule_samples(dataset_dir):
    dm = AceMapDataModule(dataset_dir, batch_size=2, augment=True)
    dm.setup("fit")
    x, y, mask = dm.train_set[0]
    c = dm.crop_size
    assert x.shape == (3, c, c) and y.shape == (8, c, c) and mask.shape == (8, c, c)
    assert x.dtype == torch.float32 and mask.dtype == torch.bool
    assert set(np.unique(y.numpy())) <= {0.0, 1.0}
    # Outside the footprint mask every label is "fail" (the crop ends under a window).
    assert bool((y[~mask] == 1).all())
    assert 0.05 < float(mask.float().mean()) < 0.9
    assert len(dm.train_set) == 6 and len(dm.val_set) == 2
    batch = next(iter(dm.train_dataloader()))
    assert batch[0].shape == (2, 3, c, c)


def test_training_windows_keep_only_labels_their_input_decides(dataset_dir):
    """A random ``train_crop`` window (after the symmetry) carries labels that equal ACE
    recomputed on the window's own input, wherever its mask is set."""

    from mlnav.ace.ace import Ace, AceParams
    from mlnav.ace.rover import rover_from_config
    from mlnav.data import schema
    from mlnav.grid import CEILING_LAYER, Grid

    dm = AceMapDataModule(dataset_dir, batch_size=2, augment=True, train_crop=96)
    dm.setup("fit")
    with h5py.File(schema.list_shards(dataset_dir)[0], "r") as f:
        config = json.loads(f.attrs["config"])
    ace = Ace(
        rover_from_config(config["rover"]), AceParams.from_config(config.get("ace")), dm.resolution
    )
    exact = Ace(ace.rover, dataclasses.replace(ace.params, noise_sigmas=0.0), dm.resolution)
    torch.manual_seed(3)
    checked = 0
    for i in range(4):
        x, y, mask = (t.numpy() for t in dm.train_set[i])
        assert x.shape == (3, 96, 96) and y.shape == mask.shape == (8, 96, 96)
        value = x[0] * dm.normalization.height_scale
        height = np.where(x[1] > 0, value, np.nan).astype(np.float32)
        ceiling = np.where(x[2] > 0, value, np.nan).astype(np.float32)
        grid = Grid(height, dm.resolution, layers={CEILING_LAYER: ceiling})
        # The labels carry ACE's noise margin from the map's height variance, which the input
        # lacks; without it ACE passes at least as much, so every pose it fails is a label
        # failure, and most of the rest agree.
        expected = exact.map(grid, bounds=False).fail
        assert mask.any()
        label = y.astype(bool)
        assert label[mask & expected].mean() > 0.995  # half-cell ties as in the augmentation test
        assert (expected == label)[mask].mean() > 0.85
        checked += int(mask.sum())
    assert checked > 1000
    # Validation keeps the whole crop.
    assert dm.val_set[0][0].shape[-1] == dm.crop_size


@pytest.mark.parametrize("bad", [100, 192, 8])
def test_bad_training_window_is_refused_with_the_fix(dataset_dir, bad):
    with pytest.raises(ValueError, match="data.train_crop"):
        AceMapDataModule(dataset_dir, train_crop=bad)


def test_pixel_accuracy_reads_the_calibrated_decision():
    """Weighted BCE (w = 4) shifts the raw logit by ln 4: pixel accuracy thresholds at ln w
    (calibrated p > 0.5), balanced accuracy at 0."""
    from mlnav.models.lightning_module import HeuristicModule

    m = HeuristicModule("unet", {"base_channels": 4, "depth": 2}, pos_weight=4.0)
    assert m.decision_logit == pytest.approx(np.log(4.0))
    y = torch.tensor([0.0, 0.0, 1.0, 1.0]).view(1, 1, 2, 2).repeat(1, 8, 1, 1)
    mask = torch.ones_like(y, dtype=torch.bool)
    # Raw logits 1.0 on the passing cells: fail at the balanced decision, pass when calibrated.
    logits = torch.tensor([1.0, -1.0, 2.0, 3.0]).view(1, 1, 2, 2).repeat(1, 8, 1, 1)
    m.val_calibrated.update(logits[mask], y[mask])
    m.val_balanced.update(logits[mask], y[mask])
    assert float(m.val_calibrated.compute()["acc"]) == 1.0
    out = m.val_balanced.compute()
    assert float(out["acc"]) == pytest.approx(0.75)  # raw logit > 0: the first cell is wrong
    assert float(out["specificity"]) == pytest.approx(0.5) and float(out["recall"]) == 1.0
    assert float(out["f1_fail"]) == pytest.approx(2 * 2 / (2 * 2 + 1))


def test_binary_counts_match_torchmetrics():
    from torchmetrics.classification import BinaryF1Score, BinaryRecall, BinarySpecificity

    from mlnav.models.lightning_module import BinaryCounts

    g = torch.Generator().manual_seed(1)
    z, t = torch.randn(4000, generator=g), torch.rand(4000, generator=g) < 0.3
    counts = BinaryCounts(0.4)
    counts.update(z[:1500], t[:1500])
    counts.update(z[1500:], t[1500:])
    out = counts.compute()
    pred = (z > 0.4).int()
    for key, ref in (
        ("recall", BinaryRecall()),
        ("specificity", BinarySpecificity()),
        ("f1_fail", BinaryF1Score()),
    ):
        assert float(out[key]) == pytest.approx(float(ref(pred, t.int())), abs=1e-6), key
    assert float(out["acc"]) == pytest.approx(float((pred.bool() == t).float().mean()))


def test_masked_counts_are_the_counts_of_the_masked_cells():
    from mlnav.models.lightning_module import BinaryCounts

    g = torch.Generator().manual_seed(2)
    z, t = torch.randn(2, 8, 9, 7, generator=g), torch.rand(2, 8, 9, 7, generator=g) < 0.4
    mask = torch.rand(2, 8, 9, 7, generator=g) < 0.6
    a, b = BinaryCounts(0.3), BinaryCounts(0.3)
    a.update(z, t, mask)
    b.update(z[mask], t[mask])
    assert [int(getattr(a, k)) for k in "tp fp tn fn".split()] == [
        int(getattr(b, k)) for k in "tp fp tn fn".split()
    ]
    assert int(a.tp + a.fp + a.tn + a.fn) == int(mask.sum())


def test_masked_loss_is_the_mean_over_the_masked_cells():
    """The mask weighs each cell's loss 0 or 1: the mean over the selected cells, with the
    gradient of that mean (and 0 on the cells outside the mask)."""
    from mlnav.models.lightning_module import masked_loss

    g = torch.Generator().manual_seed(3)
    z = torch.randn(2, 8, 6, 5, generator=g, requires_grad=True)
    y = (torch.rand(2, 8, 6, 5, generator=g) < 0.3).float()
    mask = torch.rand(2, 8, 6, 5, generator=g) < 0.5
    loss = masked_loss(z, y, mask, pos_weight=2.5)
    (grad,) = torch.autograd.grad(loss, z)
    zm = z[mask]
    want = F.binary_cross_entropy_with_logits(zm, y[mask], pos_weight=torch.tensor(2.5))
    (want_grad,) = torch.autograd.grad(want, z)
    torch.testing.assert_close(loss, want)
    torch.testing.assert_close(grad, want_grad)
    assert (grad[~mask] == 0).all()
    assert masked_loss(z, y, torch.zeros_like(mask)) == 0  # no cell: 0, not NaN


def test_batchnorm_recalibration_is_the_plain_average_of_its_batches():
    from mlnav.models.lightning_module import recalibrate_batchnorm

    g = torch.Generator().manual_seed(0)
    batches = [(torch.randn(4, 3, 8, 8, generator=g) * 2 + 5,) for _ in range(3)]
    bn = torch.nn.Sequential(torch.nn.BatchNorm2d(3)).eval()
    assert recalibrate_batchnorm(bn, batches) == 1
    every = torch.cat([b[0] for b in batches])
    np.testing.assert_allclose(bn[0].running_mean, every.mean(dim=(0, 2, 3)), rtol=1e-5)
    assert bn[0].momentum == 0.1 and not bn.training  # restored


def test_fail_fraction_spreads_over_the_split(dataset_dir):
    dm = AceMapDataModule(dataset_dir)
    dm.setup("fit")
    ds = dm.train_set
    exact = np.mean([ds.read(i)[2][dm.label_mask].mean() for i in range(len(ds))])
    assert dm.fail_fraction() == pytest.approx(exact)  # 6 samples: all of them


def test_training_on_windows_validates_whole_crops(dataset_dir, tmp_path):
    from mlnav.models.train import train

    m = train(train_cfg(dataset_dir, tmp_path / "w", "unet", "data.train_crop=96"))
    assert np.isfinite(m["val_loss"]) and 0 <= m["val_acc_pixel"] <= 1


class _StopAtEpoch(Exception):
    pass


def test_last_epochs_train_on_whole_crops_also_after_a_resume(dataset_dir, tmp_path, monkeypatch):
    """data.full_crop_epochs=1 of 2: epoch 0 trains on 96² windows, epoch 1 on whole crops,
    also when the run was killed after epoch 0 and resumed from last.ckpt."""
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import train

    seen: dict[int, set[int]] = {}
    original = HeuristicModule.training_step
    kill_at: list[int | None] = [1]

    def recording_step(self, batch, batch_idx):
        epoch = self.trainer.current_epoch
        if epoch == kill_at[0]:
            raise _StopAtEpoch
        seen.setdefault(epoch, set()).add(batch[0].shape[-1])
        return original(self, batch, batch_idx)

    monkeypatch.setattr(HeuristicModule, "training_step", recording_step)
    cfg = train_cfg(
        dataset_dir, tmp_path / "fc", "unet", "data.train_crop=96", "data.full_crop_epochs=1"
    )
    with pytest.raises(_StopAtEpoch):
        train(cfg)
    assert seen == {0: {96}} and (tmp_path / "fc" / "last.ckpt").is_file()
    kill_at[0] = None
    m = train(cfg)  # resumes at epoch 1: the whole-crop epoch
    assert seen == {0: {96}, 1: {160}}
    assert m["epochs"] == 2 and np.isfinite(m["val_loss"])


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["data.train_crop=96", "data.full_crop_epochs=3"], "0..train.max_epochs"),
        (["data.full_crop_epochs=1"], "data.train_crop"),
    ],
)
def test_bad_whole_crop_epochs_are_refused_with_the_fix(dataset_dir, tmp_path, overrides, match):
    from mlnav.models.train import train

    with pytest.raises(ValueError, match=match):
        train(train_cfg(dataset_dir, tmp_path / "bad", "unet", *overrides))


def test_train_accuracy_spreads_over_the_split(dataset_dir):
    """The train accuracy reads crops spread over the split, not its first terrains."""
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import _train_accuracy

    dm = AceMapDataModule(dataset_dir, batch_size=2)
    dm.setup("fit")
    m = HeuristicModule("unet", {"base_channels": 4, "depth": 2}).eval()
    crops = dm.whole_crop_loader().dataset.dataset  # unaugmented whole training crops

    def accuracy(indices):
        right = total = 0
        with torch.no_grad():
            for i in indices:
                x, y, mask = (t.unsqueeze(0) for t in crops[i])
                pred = m(x) > m.decision_logit
                right += int((pred == y.bool())[mask].sum())
                total += int(mask.sum())
        return right / total

    assert len(crops) == 6
    assert _train_accuracy(m, dm) == pytest.approx(accuracy(range(6)))  # all of them
    # Two crops: the first and the last of the split, not the first two.
    assert accuracy([0, 5]) != pytest.approx(accuracy([0, 1]))
    assert _train_accuracy(m, dm, n_samples=2) == pytest.approx(accuracy([0, 5]))
    assert _train_accuracy(m, dm, n_samples=2) != pytest.approx(accuracy(range(6)))


def test_bf16_mixed_precision_trains_on_cpu(dataset_dir, tmp_path):
    """train.precision=bf16-mixed (CPU autocast): float32 weights in the checkpoint, finite
    float32 loss and metrics (the logits are cast up before the loss)."""
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import train

    m = train(train_cfg(dataset_dir, tmp_path / "bf16", "unet", "train.precision=bf16-mixed"))
    assert np.isfinite(m["val_loss"]) and 0 <= m["val_acc_pixel"] <= 1
    best = HeuristicModule.load_from_checkpoint(m["best_checkpoint"])
    assert all(p.dtype == torch.float32 for p in best.parameters())
    # Under autocast the network's output is bfloat16; the loss and metrics see float32.
    x = torch.randn(2, 3, 64, 64)
    batch = (x, torch.zeros(2, 8, 64, 64), torch.ones(2, 8, 64, 64, dtype=torch.bool))
    with torch.autocast("cpu", torch.bfloat16):
        assert best(x).dtype == torch.bfloat16
        loss, logits = best._loss(batch)
    assert logits.dtype == torch.float32 and loss.dtype == torch.float32


def test_compiled_training_keeps_the_eager_weights_and_their_layout(dataset_dir, tmp_path):
    """train.compile=true: Inductor compiles the network (graphs counted), the checkpoint holds
    the same state_dict keys as the eager run's (no ``_orig_mod.`` prefix: it exports as
    usual), the weights stay within float32 reordering of eager's, and a compiled
    run resumes an eager run's folder (compile is not part of the run's identity)."""
    from torch._dynamo.utils import counters

    from mlnav.models.train import train

    eager = train(train_cfg(dataset_dir, tmp_path / "eager"))
    counters.clear()
    compiled = train(train_cfg(dataset_dir, tmp_path / "compiled", "unet", "train.compile=true"))
    assert counters["stats"]["unique_graphs"] >= 2  # training and validation graphs at least
    a = torch.load(eager["best_checkpoint"], weights_only=False)["state_dict"]
    b = torch.load(compiled["best_checkpoint"], weights_only=False)["state_dict"]
    assert list(a) == list(b)
    for key in a:
        assert torch.allclose(a[key].float(), b[key].float(), atol=1e-3), key
    assert compiled["val_loss"] == pytest.approx(eager["val_loss"], rel=1e-3)
    again = train(train_cfg(dataset_dir, tmp_path / "eager", "unet", "train.compile=true"))
    assert again["epochs"] == eager["epochs"]


def test_bf16_on_a_cpu_without_bf16_arithmetic_warns_with_the_fix(tmp_path):
    from mlnav.hardware import cpu_flags
    from mlnav.models.train import warn_emulated_bf16

    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 avx2 fma\n")
    assert cpu_flags(info) == {"fpu", "sse2", "avx2", "fma"}
    assert cpu_flags(tmp_path / "missing") is None
    with pytest.warns(UserWarning, match="train.precision=32-true"):
        assert warn_emulated_bf16("bf16-mixed", cpu_flags(info))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not warn_emulated_bf16("bf16-mixed", {"avx2", "amx_bf16"})
        assert not warn_emulated_bf16("bf16-mixed", {"avx512f", "avx512_bf16"})
        assert not warn_emulated_bf16("32-true", {"avx2"})


def test_train_writes_checkpoints_logs_metrics_and_resumes(dataset_dir, tmp_path):
    from mlnav.models.train import train

    out = tmp_path / "unet"
    m = train(train_cfg(dataset_dir, out))
    for name in ("best.ckpt", "last.ckpt", "metrics.json"):
        assert (out / name).is_file(), name
    assert (out / "logs" / "csv" / "version_0" / "metrics.csv").is_file()
    assert list((out / "logs" / "tensorboard").glob("version_0/events.out.tfevents.*"))
    saved = json.loads((out / "metrics.json").read_text())
    for key in (
        "val_acc_pixel",
        "val_balanced_acc",
        "val_auroc",
        "val_f1_fail",
        "train_acc",
        "params",
    ):
        assert key in saved
        assert np.isfinite(saved[key])
    assert 0 <= m["val_acc_pixel"] <= 1
    # last.ckpt carries the seconds trained so far (TrainClock), for a resumed run's total.
    state = torch.load(out / "last.ckpt", map_location="cpu", weights_only=False)["callbacks"]
    trained = [v["seconds"] for k, v in state.items() if "TrainClock" in k]
    assert len(trained) == 1 and 0 < trained[0] <= m["train_seconds"]
    # Started again with the same out_dir: resumes from last.ckpt (already at max_epochs),
    # and reports the training time of both sittings.
    again = train(train_cfg(dataset_dir, out))
    assert again["epochs"] == m["epochs"] and again["train_seconds"] >= trained[0]
    assert (out / "logs" / "csv" / "version_0" / "metrics.csv").is_file()  # earlier log kept


def test_training_is_deterministic_on_cpu(dataset_dir, tmp_path):
    from mlnav.models.train import train

    a = train(train_cfg(dataset_dir, tmp_path / "a"))
    b = train(train_cfg(dataset_dir, tmp_path / "b"))
    assert a["val_loss"] == b["val_loss"]


def test_binned_auroc_matches_exact():
    """Against the rank-sum (Mann-Whitney) AUROC, computed by hand."""
    from mlnav.models.lightning_module import BinnedAUROC

    g = torch.Generator().manual_seed(0)
    t = torch.rand(5000, generator=g) < 0.3
    p = torch.clamp(torch.rand(5000, generator=g) * 0.6 + 0.4 * t, 0, 1)
    m = BinnedAUROC(bins=10000)
    m.update(p[:2000], t[:2000])
    m.update(p[2000:], t[2000:])
    pos, neg = p[t], p[~t]
    exact = (pos[:, None] > neg[None]).double().mean() + 0.5 * (
        pos[:, None] == neg[None]
    ).double().mean()
    assert float(m.compute()) == pytest.approx(float(exact), abs=1e-3)


def test_per_epoch_validation_reads_pairs_spread_over_the_split(dataset_dir):
    from mlnav.data.datamodule import spread_indices

    dm = AceMapDataModule(dataset_dir, val_subset=1)
    dm.setup("fit")
    assert len(dm.val_set) == 2
    assert list(dm.val_dataloader().dataset.indices) == spread_indices(2, 1) == [0]
    assert len(dm.whole_val_dataloader().dataset) == 2
    # Spread, not the first ones: 2 of 6 are the first and the last (the helper it uses).
    assert spread_indices(6, 2) == [0, 5]
    full = AceMapDataModule(dataset_dir)
    full.setup("fit")
    assert len(full.val_dataloader().dataset) == 2
    with pytest.raises(ValueError, match="data.val_subset must be a positive"):
        AceMapDataModule(dataset_dir, val_subset=0)


def test_final_figures_see_the_whole_split_whatever_the_epochs_validate(dataset_dir, tmp_path):
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import pixel_accuracy, train

    m = train(train_cfg(dataset_dir, tmp_path / "vs", "unet", "data.val_subset=1"))
    dm = AceMapDataModule(dataset_dir, batch_size=2)
    dm.setup("fit")
    best = HeuristicModule.load_from_checkpoint(m["best_checkpoint"])
    assert m["val_acc_pixel"] == pytest.approx(pixel_accuracy(best, dm.whole_val_dataloader()))
    assert m["n_val"] == 2


def test_ema_checkpoints_hold_the_average_of_the_steps_and_resume(
    dataset_dir, tmp_path, monkeypatch
):
    """train.ema_decay=d: after optimiser step k the average is d·avg + (1 − d)·w_k (the first
    step copies); last.ckpt's state_dict is that average over every step, its
    current_model_state the raw weights, and a restart resumes from both."""
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import train

    steps: list[dict[str, torch.Tensor]] = []
    original = HeuristicModule.on_train_batch_end

    def record(self, outputs, batch, batch_idx):
        steps.append({k: p.detach().clone() for k, p in self.named_parameters()})
        return original(self, outputs, batch, batch_idx)

    monkeypatch.setattr(HeuristicModule, "on_train_batch_end", record)
    cfg = train_cfg(dataset_dir, tmp_path / "ema", "unet", "train.ema_decay=0.5")
    m = train(cfg)
    assert len(steps) == 6  # 2 epochs × 3 batches of 2
    avg = dict(steps[0])
    for w in steps[1:]:
        avg = {k: 0.5 * avg[k] + 0.5 * w[k] for k in avg}
    ckpt = torch.load(tmp_path / "ema" / "last.ckpt", map_location="cpu", weights_only=False)
    saved, raw = ckpt["state_dict"], ckpt["current_model_state"]
    for k, v in avg.items():
        torch.testing.assert_close(saved[k], v)
        torch.testing.assert_close(raw[k], steps[-1][k])
    assert any(not torch.equal(saved[k], raw[k]) for k in avg)
    # The export and the final figures read the average.
    best = HeuristicModule.load_from_checkpoint(m["best_checkpoint"])
    loaded = dict(best.named_parameters())
    best_ckpt = torch.load(m["best_checkpoint"], map_location="cpu", weights_only=False)
    for k in avg:
        torch.testing.assert_close(loaded[k].detach(), best_ckpt["state_dict"][k])
    again = train(cfg)  # already at max_epochs: resumes, trains nothing
    assert again["epochs"] == m["epochs"] and len(steps) == 6


def test_ema_on_windows_saves_whole_crop_statistics_of_the_averaged_weights(dataset_dir, tmp_path):
    """Windows + EMA: the BatchNorm statistics in best.ckpt are re-estimated on whole crops
    for the averaged weights it holds (the recalibration runs after the average is swapped
    in), not for the raw weights."""
    import copy

    from mlnav.models.lightning_module import HeuristicModule, recalibrate_batchnorm
    from mlnav.models.train import train

    m = train(
        train_cfg(dataset_dir, tmp_path / "ew", "unet", "data.train_crop=96", "train.ema_decay=0.5")
    )
    best = HeuristicModule.load_from_checkpoint(m["best_checkpoint"])
    dm = AceMapDataModule(dataset_dir, batch_size=2)
    dm.setup("fit")
    again = copy.deepcopy(best)
    with torch.no_grad():
        assert recalibrate_batchnorm(again, dm.whole_crop_loader()) > 0
    for (name, a), b in zip(best.named_buffers(), again.buffers(), strict=True):
        if name.endswith(("running_mean", "running_var")):
            torch.testing.assert_close(a, b, msg=name)


@pytest.mark.parametrize("bad", ["1.0", "0", "-0.5", "fast"])
def test_bad_ema_decay_is_refused_with_the_fix(dataset_dir, tmp_path, bad):
    from mlnav.models.train import train

    with pytest.raises(ValueError, match="train.ema_decay must lie strictly between 0 and 1"):
        train(train_cfg(dataset_dir, tmp_path / "bad_ema", "unet", f"train.ema_decay={bad}"))
    assert not (tmp_path / "bad_ema").exists()


def test_last_checkpoint_is_every_epoch_even_without_a_better_val_loss(
    dataset_dir, tmp_path, monkeypatch
):
    """val_loss made worse every epoch: best.ckpt stays at epoch 0, but last.ckpt (what a
    stopped run resumes from) holds the final epoch, so no epoch is trained twice."""
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import train

    original = HeuristicModule._loss

    def worse_every_epoch(self, batch):
        loss, logits = original(self, batch)
        return (loss if self.training else loss + self.current_epoch), logits

    monkeypatch.setattr(HeuristicModule, "_loss", worse_every_epoch)
    train(train_cfg(dataset_dir, tmp_path / "last", "unet"))

    def step_of(name):
        ckpt = torch.load(tmp_path / "last" / name, map_location="cpu", weights_only=False)
        return ckpt["epoch"], ckpt["global_step"]

    assert step_of("best.ckpt") == (0, 3)
    assert step_of("last.ckpt") == (1, 6)  # 2 epochs × 3 batches
    assert sorted(p.name for p in (tmp_path / "last").glob("*.ckpt")) == ["best.ckpt", "last.ckpt"]


def refine_cfg(checkpoint, dataset_dir, out_dir, *extra):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(
            "refine",
            overrides=[
                f"checkpoint={checkpoint}",
                f"dataset_dir={dataset_dir}",
                f"out_dir={out_dir}",
                "scale=test",
                "refiner.train_crops=6",
                "refiner.epochs=3",
                "refiner.hidden=8",
                "threads=1",
                *extra,
            ],
        )
    return OmegaConf.to_container(cfg, resolve=True)


def test_refine_fits_a_refiner_that_exports_and_scores_the_whole_split(
    dataset_dir, tmp_path, monkeypatch, capsys
):
    """pipelines.refine on a trained U-Net: tau holds `fraction` of the interior poses of the
    training crops; the checkpoint rebuilds the U-Net (its weights unchanged) with the
    refiner, changes only the band's logits, scores as metrics.json says, exports with
    parity and loads in the planner; a second fit with the same seed is the same; a refined
    checkpoint or a missing one is refused."""
    from mlnav.models.components.refined_unet import RefinedUNet
    from mlnav.models.export import export_checkpoint, load_model_from_checkpoint
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.refine import refine
    from mlnav.models.train import pixel_accuracy, train
    from mlnav.planner.heuristic_onnx import OnnxHeuristic

    train(train_cfg(dataset_dir, tmp_path / "unet", "unet", "train.max_epochs=1"))
    src = tmp_path / "unet" / "best.ckpt"
    m = refine(refine_cfg(src, dataset_dir, tmp_path / "refined", "refiner.fraction=0.3"))
    assert m["refine_fit_poses"] > 0 and 0 < m["refine_tau"]
    assert (tmp_path / "refined" / "metrics.json").is_file()
    base = HeuristicModule.load_from_checkpoint(str(src), map_location="cpu").eval()
    refined = HeuristicModule.load_from_checkpoint(m["best_checkpoint"], map_location="cpu").eval()
    for k, v in base.model.state_dict().items():
        assert torch.equal(refined.model.unet.state_dict()[k], v), k
    dm = AceMapDataModule(dataset_dir, batch_size=2, augment=False)
    dm.setup("fit")
    # tau: the 0.3 quantile of |z − center| over the training crops' interior poses
    ref = refined.model.refiner
    dist = []
    with torch.no_grad():
        for i in range(len(dm.train_set)):
            z = base(dm.train_set[i][0][None])
            dist.append((z - ref.center).abs()[ref.interior(z).expand_as(z)].numpy())
            band = ref.in_band(z)
            out = refined(dm.train_set[i][0][None])
            assert torch.equal(out[~band], z[~band])
    assert m["refine_tau"] == pytest.approx(np.quantile(np.concatenate(dist), 0.3), rel=1e-6)
    assert m["val_acc_pixel"] == pytest.approx(pixel_accuracy(refined, dm.whole_val_dataloader()))
    report = export_checkpoint(m["best_checkpoint"], tmp_path / "r.onnx", dataset_dir=dataset_dir)
    assert report.parity_random <= 1e-4 and report.parity_dataset <= 1e-4
    model, _ = load_model_from_checkpoint(m["best_checkpoint"])
    assert isinstance(model, RefinedUNet) and m["refiner"]["tau"] == m["refine_tau"]
    # the refined network keeps its dataset's ACE version through training and export
    onnx_file = OnnxHeuristic(tmp_path / "r.onnx", threads=1, expected_ace_version=ACE_VERSION)
    assert onnx_file.metadata.model == "unet"
    # its latency on the dataset's validation crops, with ORT's per-operator profile
    import sys

    from benchmarks import bench_heuristic

    argv = ["bench_heuristic.py", "--onnx", str(tmp_path / "r.onnx"), "--dataset",
            str(dataset_dir), "--val-crops", "2", "--runs", "20", "--profile",
            "--json", str(tmp_path / "b.json")]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    bench_heuristic.main()
    figures = json.loads((tmp_path / "b.json").read_text())
    assert figures["r_ort1_ms"] > 0 and figures["r_crop_size"] == dm.crop_size
    assert "NonZero" in capsys.readouterr().out  # the refiner's ops in the profile
    # Table II: the refined U-Net is a row of its own beside its source, each its own export
    from mlnav.report.table2 import compare_models

    md = compare_models(tmp_path, dataset_dir, tmp_path / "reports").read_text()
    assert "| U-Net |" in md and "| U-Net + refiner |" in md and "on 2 validation crops" in md
    rows = {r["model"]: r for r in csv.DictReader((tmp_path / "reports" / "models.csv").open())}
    assert float(rows["U-Net + refiner"]["val_acc"]) == pytest.approx(100 * m["val_acc_pixel"])
    assert (
        float(rows["U-Net"]["val_acc"]) < 100.0 and rows["U-Net + refiner"]["paper_val_acc"] == ""
    )
    assert float(rows["U-Net + refiner"]["params"]) > float(rows["U-Net"]["params"])
    again = refine(refine_cfg(src, dataset_dir, tmp_path / "again", "refiner.fraction=0.3"))
    assert again["val_acc_pixel"] == m["val_acc_pixel"]  # seeded: the same fit
    twin = torch.load(again["best_checkpoint"], map_location="cpu", weights_only=False)
    for k, v in refined.state_dict().items():
        assert torch.equal(twin["state_dict"][k], v), k
    with pytest.raises(ValueError, match="already refined"):
        refine(refine_cfg(m["best_checkpoint"], dataset_dir, tmp_path / "again"))
    with pytest.raises(FileNotFoundError, match="train a U-Net"):
        refine(refine_cfg(tmp_path / "none.ckpt", dataset_dir, tmp_path / "none"))
    with pytest.raises(ValueError, match="max_poses must be a whole number ≥ 1"):
        refine(refine_cfg(src, dataset_dir, tmp_path / "capped", "refiner.max_poses=0"))
    assert not (tmp_path / "capped").exists()
    with pytest.raises(ValueError, match="model.kwargs of unet has no refine; valid: "):
        train(train_cfg(dataset_dir, tmp_path / "no", "unet", "+model.kwargs.refine.tau=1"))
