"""Training stage on the test-scale dataset: outputs, resume, determinism, comparison."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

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
    torch.manual_seed(3)
    checked = 0
    for i in range(4):
        x, y, mask = (t.numpy() for t in dm.train_set[i])
        assert x.shape == (3, 96, 96) and y.shape == mask.shape == (8, 96, 96)
        value = x[0] * dm.normalization.height_scale
        height = np.where(x[1] > 0, value, np.nan).astype(np.float32)
        ceiling = np.where(x[2] > 0, value, np.nan).astype(np.float32)
        grid = Grid(height, dm.resolution, layers={CEILING_LAYER: ceiling})
        expected = ace.map(grid, bounds=False).fail
        assert mask.any()
        agree = (expected == y.astype(bool))[mask].mean()
        assert agree > 0.995, agree  # half-cell ties as in the augmentation test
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


@pytest.mark.parametrize("kind", ["bce", "focal"])
def test_masked_loss_is_the_mean_over_the_masked_cells(kind):
    """The mask weighs each cell's loss 0 or 1: the mean over the selected cells, with the
    gradient of that mean (and 0 on the cells outside the mask)."""
    from mlnav.models.lightning_module import masked_loss

    g = torch.Generator().manual_seed(3)
    z = torch.randn(2, 8, 6, 5, generator=g, requires_grad=True)
    y = (torch.rand(2, 8, 6, 5, generator=g) < 0.3).float()
    mask = torch.rand(2, 8, 6, 5, generator=g) < 0.5
    loss = masked_loss(z, y, mask, kind, pos_weight=2.5)
    (grad,) = torch.autograd.grad(loss, z)
    zm = z[mask]
    bce = F.binary_cross_entropy_with_logits(
        zm, y[mask], pos_weight=torch.tensor(2.5) if kind == "bce" else None, reduction="none"
    )
    want = bce.mean() if kind == "bce" else ((1 - torch.exp(-bce)) ** 2 * bce).mean()
    (want_grad,) = torch.autograd.grad(want, z)
    torch.testing.assert_close(loss, want)
    torch.testing.assert_close(grad, want_grad)
    assert (grad[~mask] == 0).all()
    assert masked_loss(z, y, torch.zeros_like(mask), kind) == 0  # no cell: 0, not NaN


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
    the same state_dict keys as the eager run's (no ``_orig_mod.`` prefix: it warm-starts and
    exports as usual), the weights stay within float32 reordering of eager's, and a compiled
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
    # Started again with the same out_dir: resumes from last.ckpt (already at max_epochs).
    again = train(train_cfg(dataset_dir, out))
    assert again["epochs"] == m["epochs"]
    assert (out / "logs" / "csv" / "version_0" / "metrics.csv").is_file()  # earlier log kept


def test_warm_start_copies_the_weights_and_refuses_another_model(dataset_dir, tmp_path):
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import train

    first = tmp_path / "first"
    train(train_cfg(dataset_dir, first))
    src = first / "best.ckpt"
    # lr 0: the warm-started run's weights stay exactly the source's (BatchNorm statistics,
    # buffers, do move); from random weights they would differ.
    warm = tmp_path / "warm"
    overrides = [f"train.init_from={src}", "train.max_epochs=1", "train.lr=0.0"]
    m = train(train_cfg(dataset_dir, warm, "unet", *overrides))
    a = dict(HeuristicModule.load_from_checkpoint(str(src)).model.named_parameters())
    b = dict(HeuristicModule.load_from_checkpoint(m["best_checkpoint"]).model.named_parameters())
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    # Context blocks may grow over the trained U-Net: its weights copied, the blocks added.
    ctx = "model.kwargs.context_dilations=[2]"
    grown = train(train_cfg(dataset_dir, tmp_path / "grown", "unet", *overrides, ctx))
    ckpt = HeuristicModule.load_from_checkpoint(grown["best_checkpoint"])
    c = dict(ckpt.model.named_parameters())
    assert {k for k in c if not k.startswith("context.")} == a.keys()
    assert all(torch.equal(a[k], c[k]) for k in a) and "context.0.body.3.weight" in c
    with pytest.raises(ValueError, match="has model_kwargs=.*context_dilations"):  # not a growth
        other = (
            f"train.init_from={grown['best_checkpoint']}",
            "model.kwargs.context_dilations=[3]",
        )
        train(train_cfg(dataset_dir, tmp_path / "regrown", "unet", *other))
    with pytest.raises(ValueError, match="has model_kwargs=.*warm-start only from the same"):
        train(
            train_cfg(
                dataset_dir,
                tmp_path / "other",
                "unet",
                f"train.init_from={src}",
                "model.kwargs.up_mode=bilinear",
            )
        )
    assert not (tmp_path / "other").exists()  # refused before any output
    with pytest.raises(FileNotFoundError, match="no such checkpoint"):
        train(train_cfg(dataset_dir, tmp_path / "none", "unet", "train.init_from=/no/such.ckpt"))
    (tmp_path / "junk.ckpt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="is not a pipelines.train checkpoint"):
        junk = f"train.init_from={tmp_path}/junk.ckpt"
        train(train_cfg(dataset_dir, tmp_path / "j", "unet", junk))
    assert not (tmp_path / "j").exists()


def test_warm_start_may_switch_the_morph_min_to_ace_rules(dataset_dir, tmp_path):
    """morph_occluded='ace' over a 'measured' run: the weights are copied (no weight depends
    on the filters), the rules come from the dataset's ACE, and the export reads them."""
    from mlnav.data.datamodule import AceMapDataModule
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import train

    first = tmp_path / "first"
    train(train_cfg(dataset_dir, first))
    src = first / "best.ckpt"
    overrides = [f"train.init_from={src}", "train.max_epochs=1", "train.lr=0.0"]
    m = train(
        train_cfg(
            dataset_dir, tmp_path / "ace", "unet", *overrides, "model.kwargs.morph_occluded=ace"
        )
    )
    a = HeuristicModule.load_from_checkpoint(str(src))
    b = HeuristicModule.load_from_checkpoint(m["best_checkpoint"])
    pa, pb = dict(a.model.named_parameters()), dict(b.model.named_parameters())
    assert pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)
    ace = AceMapDataModule(dataset_dir).ace
    kw = b.hparams["model_kwargs"]
    assert kw["morph_occluded"] == "ace"
    assert kw["morph_bridges"] == [[int(r), float(s)] for r, s in ace.bridges]  # none at 0.1 m
    assert kw["morph_hole_depth"] == ace.params.occluded_hole_depth
    assert b.model.morph.occluded_rules is not None and a.model.morph.occluded_rules is None


def test_warm_start_widens_or_narrows_the_levels_but_not_both(dataset_dir, tmp_path):
    """widths over a base_channels run: every source weight in the leading channels of the
    wide one, zero on its new input channels (lr 0 keeps them: UNet.widen_from); narrower
    levels keep the source's channels of largest BatchNorm scale (UNet.narrow_from). Wider
    and narrower levels at once, or a widening together with an MLP head's growth, are
    refused before any output."""
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import train

    src = train(train_cfg(dataset_dir, tmp_path / "narrow"))["best_checkpoint"]  # [4, 8, 16]
    overrides = [f"train.init_from={src}", "train.max_epochs=1", "train.lr=0.0"]
    wide = train(
        train_cfg(
            dataset_dir, tmp_path / "wide", "unet", *overrides, "model.kwargs.widths=[8,8,20]"
        )
    )
    a = dict(HeuristicModule.load_from_checkpoint(src).model.named_parameters())
    b = dict(HeuristicModule.load_from_checkpoint(wide["best_checkpoint"]).model.named_parameters())
    assert a.keys() == b.keys() and wide["params"] > sum(p.numel() for p in a.values())
    w0, w1 = a["stem.3.weight"], b["stem.3.weight"]  # level 0: 4 → 8 channels
    assert w1.shape == (8, 8, 3, 3) and torch.equal(w1[:4, :4], w0) and not w1[:4, 4:].any()
    assert torch.equal(b["downs.1.1.0.weight"][:16, :8], a["downs.1.1.0.weight"])  # 8 → 20

    thin = train(
        train_cfg(
            dataset_dir, tmp_path / "thin", "unet", *overrides, "model.kwargs.widths=[4,8,12]"
        )
    )
    c = dict(HeuristicModule.load_from_checkpoint(thin["best_checkpoint"]).model.named_parameters())
    assert a.keys() == c.keys() and thin["params"] < sum(p.numel() for p in a.values())
    assert torch.equal(c["stem.3.weight"], a["stem.3.weight"])  # levels 0, 1 as they were
    gamma = a["downs.1.1.4.weight"]  # the bottleneck's output BatchNorm: 16 → 12 channels
    kept = torch.sort(torch.topk(gamma.abs(), 12).indices).values
    assert torch.equal(c["downs.1.1.4.weight"], gamma[kept])
    assert torch.equal(c["ups.0.up.weight"], a["ups.0.up.weight"][kept])  # it reads them
    head = "model.kwargs.head_hidden=16"
    for name, bad, match in [
        ("mixed", ["model.kwargs.widths=[8,8,12]"], "widens every level or narrows every level"),
        ("mlp", [head, "model.kwargs.widths=[8,8,20]"], "in two warm starts"),
        (
            "thin-mlp",
            [head, "model.kwargs.widths=[4,8,12]"],
            "narrow the levels and grow head_hidden",
        ),
    ]:
        out = tmp_path / name
        with pytest.raises(ValueError, match=match):
            train(train_cfg(dataset_dir, out, "unet", f"train.init_from={src}", *bad))
        assert not out.exists()


def test_warm_start_grows_an_mlp_head_that_holds_the_linear_one(dataset_dir, tmp_path):
    """head_hidden over a linear-head run: hidden units 0..2C−1 carry ReLU(±y) of the C
    features, the head reads them with [W, −W] and the source's bias (lr 0 keeps them), the
    rest of the net is the source's; another width over a grown run is not a growth."""
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import train

    src = train(train_cfg(dataset_dir, tmp_path / "linear"))["best_checkpoint"]
    overrides = [f"train.init_from={src}", "train.max_epochs=1", "train.lr=0.0"]
    grown = train(
        train_cfg(dataset_dir, tmp_path / "mlp", "unet", *overrides, "model.kwargs.head_hidden=11")
    )
    a = dict(HeuristicModule.load_from_checkpoint(src).model.named_parameters())
    b = dict(
        HeuristicModule.load_from_checkpoint(grown["best_checkpoint"]).model.named_parameters()
    )
    c = a["head.weight"].shape[1]  # base_channels of TINY
    assert {k for k in b if not k.startswith("head_mlp.")} == a.keys()
    assert all(torch.equal(a[k], b[k]) for k in a if not k.startswith("head."))
    eye = torch.eye(c)[:, :, None, None]
    assert torch.equal(b["head_mlp.0.weight"][: 2 * c], torch.cat([eye, -eye]))
    assert torch.count_nonzero(b["head_mlp.0.bias"][: 2 * c]) == 0
    w = a["head.weight"]
    assert torch.equal(b["head.weight"], torch.cat([w, -w, torch.zeros_like(w[:, :3])], dim=1))
    assert torch.equal(b["head.bias"], a["head.bias"])
    with pytest.raises(ValueError, match="has model_kwargs=.*head_hidden"):
        regrow = (f"train.init_from={grown['best_checkpoint']}", "model.kwargs.head_hidden=12")
        train(train_cfg(dataset_dir, tmp_path / "regrown", "unet", *regrow))
    with pytest.raises(ValueError, match=f"give head_hidden ≥ {2 * c}"):
        narrow = (f"train.init_from={src}", f"model.kwargs.head_hidden={2 * c - 1}")
        train(train_cfg(dataset_dir, tmp_path / "narrow", "unet", *narrow))


def test_warm_start_grows_a_footprint_correction_that_reads_the_belly(dataset_dir, tmp_path):
    """footprint_belly with footprint_hidden over a plain run: the belly offsets come from the
    dataset's rover, the source's weights are copied; the belly reading cannot be added to a
    correction trained without it."""
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import footprint_kwargs, train

    wanted = footprint_kwargs(AceMapDataModule(dataset_dir).ace)
    window = f"model.kwargs.morph_kernels=[{wanted['footprint_window']}]"
    src = train(train_cfg(dataset_dir, tmp_path / "plain", "unet", window))["best_checkpoint"]
    fp = [window, "model.kwargs.footprint_hidden=5", "train.lr=0.0", "train.max_epochs=1"]
    belly = "model.kwargs.footprint_belly=true"
    grown = train(
        train_cfg(dataset_dir, tmp_path / "b", "unet", f"train.init_from={src}", *fp, belly)
    )
    a = HeuristicModule.load_from_checkpoint(src)
    b = HeuristicModule.load_from_checkpoint(grown["best_checkpoint"])
    pa, pb = dict(a.model.named_parameters()), dict(b.model.named_parameters())
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    assert b.model.footprint.n_belly == len(wanted["footprint_belly_offsets"][0]) > 0
    assert b.hparams.model_kwargs["footprint_belly_offsets"] == wanted["footprint_belly_offsets"]
    wheels_only = train(
        train_cfg(dataset_dir, tmp_path / "w", "unet", f"train.init_from={src}", *fp)
    )
    with pytest.raises(ValueError, match="footprint_belly grows only with the correction"):
        init = f"train.init_from={wheels_only['best_checkpoint']}"
        train(train_cfg(dataset_dir, tmp_path / "wb", "unet", init, *fp, belly))
    assert not (tmp_path / "wb").exists()


def test_warm_start_grows_a_footprint_correction_with_its_own_lr(dataset_dir, tmp_path):
    """footprint_hidden over a plain run: the source's weights, the dataset rover's wheel
    offsets filled in, the same predictions at the start (its output layer is zero); with
    train.lr_scales the new part trains at its own lr (a bad key is refused), and the margin
    head reads the features of the corrected logits' forward pass."""
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import footprint_kwargs, train, warm_start

    dm = AceMapDataModule(dataset_dir, batch_size=2)
    dm.setup("fit")
    wanted = footprint_kwargs(dm.ace)  # the test grid's wheel window: 7 cells
    window = f"model.kwargs.morph_kernels=[{wanted['footprint_window']}]"
    src = train(train_cfg(dataset_dir, tmp_path / "plain", "unet", window))["best_checkpoint"]
    fp = [window, "model.kwargs.footprint_hidden=5"]
    grown = train(
        train_cfg(
            dataset_dir, tmp_path / "fp", "unet", f"train.init_from={src}", "train.lr=0.0", *fp
        )
    )
    a = HeuristicModule.load_from_checkpoint(src).eval()
    b = HeuristicModule.load_from_checkpoint(grown["best_checkpoint"]).eval()
    pa, pb = dict(a.model.named_parameters()), dict(b.model.named_parameters())
    assert {k for k in pb if not k.startswith("footprint.")} == pa.keys()
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    assert {k: b.hparams.model_kwargs[k] for k in wanted} == wanted
    assert [g["lr"] for g in b.configure_optimizers()["optimizer"].param_groups] == [0.0]
    # At the start (before training moves BatchNorm statistics) it predicts what the source
    # does: the correction's output layer is zero.
    kw = dict(a.hparams.model_kwargs, footprint_hidden=5, **wanted)
    start = HeuristicModule(**{**a.hparams, "model_kwargs": kw})
    warm_start(start, src)
    x = dm.val_set[0][0][None]
    with torch.no_grad():
        torch.testing.assert_close(start.eval()(x), a(x))
    scaled = HeuristicModule("unet", kw, lr=1e-3, lr_scales={"footprint": 10.0})
    groups = scaled.configure_optimizers()["optimizer"].param_groups
    assert [g["lr"] for g in groups] == [1e-3, 1e-2]
    assert {id(p) for p in groups[1]["params"]} == {
        id(p) for p in scaled.model.footprint.parameters()
    }
    with pytest.raises(ValueError, match="'nope', not a part of this network.*footprint"):
        HeuristicModule("unet", kw, lr_scales={"nope": 2.0})
    # The margin head reads the features of the same forward pass that gives the corrected
    # logits (UNet.logits_and_features): the two work together.
    both = HeuristicModule(**{**a.hparams, "model_kwargs": kw, "margin_weight": 0.5}).eval()
    with torch.no_grad():
        both.model.footprint.out.bias.fill_(0.3)  # a correction that changes the logits
        y, mask = dm.val_set[0][1][None], dm.val_set[0][2][None]
        margin = torch.zeros_like(y)
        loss, logits, margin_loss = both._losses((x, y, mask, margin))
        torch.testing.assert_close(logits, both(x).float())
        torch.testing.assert_close(
            logits,
            both.model.cell_outputs(both.model.features(x), both.model.head, x.shape[-2:]) + 0.3,
        )
    assert margin_loss is not None and torch.isfinite(margin_loss)


@pytest.mark.parametrize("schedule", ["epoch", "step"])
def test_lr_schedule_decays_per_epoch_or_per_step_to_zero(dataset_dir, tmp_path, schedule):
    """Cosine to 0 at the run's end: "epoch" steps once per epoch, "step" once per optimiser
    step (last.ckpt holds the scheduler's state after the final epoch)."""
    from mlnav.models.train import train

    out = tmp_path / schedule
    train(
        train_cfg(dataset_dir, out, "unet", "train.max_epochs=2", f"train.lr_schedule={schedule}")
    )
    ckpt = torch.load(out / "last.ckpt", map_location="cpu", weights_only=False)
    (sched,) = ckpt["lr_schedulers"]
    steps = ckpt["global_step"]
    assert steps > 2
    assert sched["last_epoch"] == (2 if schedule == "epoch" else steps)
    assert sched["_last_lr"][0] == pytest.approx(0.0, abs=1e-12)


def test_bad_lr_schedule_is_refused_with_the_fix(dataset_dir, tmp_path):
    from mlnav.models.train import train

    with pytest.raises(ValueError, match="train.lr_schedule='cosine' is not a schedule; valid"):
        train(train_cfg(dataset_dir, tmp_path / "bad", "unet", "train.lr_schedule=cosine"))
    assert not (tmp_path / "bad").exists()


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


def test_checkpoint_kwargs_without_morph_kernels_mean_a_plain_unet():
    """Checkpoints from before morph_kernels (session 7) hold a plain U-Net: their stored
    model_kwargs lack the key, and loading them must not build the new default."""
    from mlnav.models.factory import build_model
    from mlnav.models.lightning_module import HeuristicModule

    old = HeuristicModule("unet", {"base_channels": 4, "depth": 2})
    new = HeuristicModule("unet", {"base_channels": 4, "depth": 2, "morph_kernels": [11]})
    assert old.model.morph.kernels == () and new.model.morph.kernels == (11,)
    assert build_model("unet", base_channels=4, depth=2).morph.kernels == (11,)  # the default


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


@pytest.mark.parametrize(("train_crop", "cached"), [(None, False), (96, False), (96, True)])
def test_margin_targets_move_with_the_labels(dataset_dir, tmp_path, train_crop, cached):
    """With margin_targets a training sample carries its labels' ACE decision margins, through
    the same window and symmetry, computed per sample or read from the cache: the margin's
    sign is the label wherever a limit decides it (ties within float noise of a limit aside),
    and validation samples carry none."""
    dm = AceMapDataModule(
        dataset_dir,
        batch_size=2,
        augment=True,
        train_crop=train_crop,
        margin_targets=True,
        margin_cache=tmp_path / "margins" if cached else None,
    )
    dm.setup("fit", progress=False)
    torch.manual_seed(5)
    checked = 0
    for i in range(4):
        x, y, mask, margin = dm.train_set[i]
        assert margin.shape == y.shape and margin.dtype == torch.float32
        decided = mask & torch.isfinite(margin) & (margin.abs() > 1e-5)
        assert bool(((margin > 0) == y.bool())[decided].all())
        checked += int(decided.sum())
    assert checked > 1000
    assert len(dm.val_set[0]) == 3 and len(next(iter(dm.whole_crop_loader(2)))) == 3


def test_masked_margin_loss_is_the_clipped_squared_error_of_the_defined_cells():
    from mlnav.models.lightning_module import masked_margin_loss

    pred = torch.tensor([0.5, 0.0, 1.0, 9.0])
    margin = torch.tensor([0.05, -0.5, float("nan"), 0.1])
    mask = torch.tensor([True, True, True, False])
    # scale 0.1: targets 0.5 and clip(-5) = -1; the NaN cell and the masked cell drop out:
    # ((0.5 - 0.5)² + (0 + 1)²) / 2 = 0.5
    assert float(masked_margin_loss(pred, margin, mask, 0.1)) == pytest.approx(0.5)
    assert float(masked_margin_loss(pred, margin, torch.zeros(4, dtype=torch.bool), 0.1)) == 0


def test_margin_head_learns_on_one_batch_from_a_zero_start(dataset_dir):
    """The training-only head starts at zero (no gradient into the features yet) and its
    margin loss falls by half on a fixed batch."""
    from mlnav.models.lightning_module import HeuristicModule, masked_margin_loss

    dm = AceMapDataModule(dataset_dir, batch_size=2, augment=False, margin_targets=True)
    dm.setup("fit")
    x, y, mask, margin = (
        torch.stack(t) for t in zip(dm.train_set[0], dm.train_set[1], strict=True)
    )
    module = HeuristicModule("unet", {"base_channels": 4, "depth": 2}, margin_weight=1.0)
    assert not module.margin_head.weight.any() and not module.margin_head.bias.any()
    opt = torch.optim.Adam(module.parameters(), lr=1e-2)
    losses = []
    for _ in range(40):
        opt.zero_grad()
        feats = module.model.features(x)
        pred = module.model.cell_outputs(feats, module.margin_head, x.shape[-2:])
        loss = masked_margin_loss(pred, margin, mask, module.hparams.margin_scale)
        loss.backward()
        opt.step()
        losses.append(float(loss))
    assert losses[-1] < 0.5 * losses[0], losses
    # The U-Net's own output is features then its head, as before the split.
    torch.testing.assert_close(
        module.model(x),
        module.model.cell_outputs(module.model.features(x), module.model.head, x.shape[-2:]),
    )


def test_margin_regression_trains_a_head_the_export_leaves_out(dataset_dir, tmp_path):
    from mlnav.models.export import load_model_from_checkpoint
    from mlnav.models.train import train

    out = tmp_path / "margin"
    m = train(train_cfg(dataset_dir, out, "unet", "train.margin_weight=1.0"))
    log = (out / "logs" / "csv" / "version_0" / "metrics.csv").read_text().splitlines()[0]
    assert "train_margin_loss_epoch" in log and "train_label_loss_epoch" in log
    state = torch.load(m["best_checkpoint"], map_location="cpu", weights_only=False)["state_dict"]
    assert state["margin_head.weight"].abs().sum() > 0  # trained away from its zero start
    model, _ = load_model_from_checkpoint(m["best_checkpoint"])
    assert not any("margin" in k for k in model.state_dict())
    assert model(torch.zeros(1, 3, 160, 160)).shape == (1, 8, 160, 160)


@pytest.mark.parametrize(
    ("model", "overrides", "match"),
    [
        ("unet", ["train.margin_weight=-1"], "train.margin_weight=-1 must be a number >= 0"),
        ("unet", ["train.margin_weight=fast"], "train.margin_weight='fast' must be a number"),
        ("unet", ["train.margin_weight=1", "train.margin_scale=0"], "margin_scale=0"),
        ("segnet", ["train.margin_weight=1"], "not segnet; or train.margin_weight=0"),
    ],
)
def test_bad_margin_config_is_refused_with_the_fix(dataset_dir, tmp_path, model, overrides, match):
    from mlnav.models.train import train

    with pytest.raises(ValueError, match=match):
        train(train_cfg(dataset_dir, tmp_path / "bad_margin", model, *overrides))
    assert not (tmp_path / "bad_margin").exists()


def test_defer_tau_leaves_the_refiners_band_out_of_the_loss(dataset_dir, tmp_path):
    """train.defer_tau: the loss is the masked loss over the poses at least tau from the
    decision logit; labels inside the band do not change it, labels outside do; a run with
    it trains and its checkpoint keeps the setting."""
    from mlnav.models.lightning_module import HeuristicModule, masked_loss
    from mlnav.models.train import train

    dm = AceMapDataModule(dataset_dir, batch_size=2, augment=False)
    dm.setup("fit", progress=False)
    x, y, mask = next(iter(dm.train_dataloader()))[:3]
    torch.manual_seed(0)
    plain = HeuristicModule("unet", {"base_channels": 4, "depth": 2}, pos_weight=2.0).eval()
    with torch.no_grad():
        z = plain(x)
    tau = float((z - plain.decision_logit).abs()[mask].median())  # half the masked poses
    deferring = HeuristicModule(
        "unet", {"base_channels": 4, "depth": 2}, pos_weight=2.0, defer_tau=tau
    ).eval()
    deferring.load_state_dict(plain.state_dict())
    band = (z - plain.decision_logit).abs() < tau
    assert 0 < int((band & mask).sum()) < int(mask.sum())
    with torch.no_grad():
        loss = deferring._loss((x, y, mask))[0]
        want = masked_loss(z, y, mask & ~band, "bce", 2.0)
        assert float(loss) == pytest.approx(float(want), rel=1e-6)
        assert float(loss) != pytest.approx(float(plain._loss((x, y, mask))[0]), rel=1e-3)
        flipped_in = torch.where(band, 1 - y, y)  # labels inside the band: no change
        assert float(deferring._loss((x, flipped_in, mask))[0]) == pytest.approx(float(loss))
        flipped_out = torch.where(band, y, 1 - y)
        assert float(deferring._loss((x, flipped_out, mask))[0]) > float(loss)
    m = train(train_cfg(dataset_dir, tmp_path / "d", "unet", "train.max_epochs=1",
                        f"train.defer_tau={tau}"))  # fmt: skip
    ckpt = torch.load(m["best_checkpoint"], map_location="cpu", weights_only=False)
    assert ckpt["hyper_parameters"]["defer_tau"] == pytest.approx(tau)


@pytest.mark.parametrize("value", ["-0.5", "inf", "wide"])
def test_bad_defer_tau_is_refused_with_the_fix(dataset_dir, tmp_path, value):
    from mlnav.models.train import train

    with pytest.raises(ValueError, match="train.defer_tau=.* must be a finite number ≥ 0"):
        train(train_cfg(dataset_dir, tmp_path / "bad_defer", "unet", f"train.defer_tau={value}"))
    assert not (tmp_path / "bad_defer").exists()


def test_margin_cache_holds_the_margins_resumes_and_refuses_another_dataset(dataset_dir, tmp_path):
    from mlnav.data import margin_cache as mc

    cache = tmp_path / "margins"
    kw = {"batch_size": 2, "augment": False, "margin_targets": True}
    dm = AceMapDataModule(dataset_dir, margin_cache=cache, num_workers=2, **kw)
    dm.setup("fit", progress=False)  # one process per shard, two at a time
    live = AceMapDataModule(dataset_dir, **kw)
    live.setup("fit")
    for i in range(len(dm.train_set)):
        cached, computed = dm.train_set[i][3], live.train_set[i][3].clamp(-1, 1)
        assert torch.equal(torch.isnan(cached), torch.isnan(computed))
        # float16: 2^-11 relative, under 5e-4 absolute on [-1, 1]
        torch.testing.assert_close(cached, computed, atol=5e-4, rtol=0, equal_nan=True)
    files = sorted(cache.glob("train/shard-*.h5"))
    assert len(files) == len(dm.train_set.shards) and not list(cache.rglob(".*.tmp"))
    # Resume: only the missing file is written again.
    kept = {f: f.stat().st_mtime_ns for f in files[1:]}
    files[0].unlink()
    AceMapDataModule(dataset_dir, margin_cache=cache, **kw).setup("fit", progress=False)
    assert files[0].is_file() and all(f.stat().st_mtime_ns == t for f, t in kept.items())
    # A cache of another dataset is refused with the fix.
    with h5py.File(files[0], "a") as f:
        f.attrs["dataset_hash"] = "0123456789abcdef"
    with pytest.raises(ValueError, match="belongs to another dataset .* data.margin_cache"):
        AceMapDataModule(dataset_dir, margin_cache=cache, **kw).setup("fit", progress=False)
    with pytest.raises(ValueError, match="data.margin_cache is set but no margins are trained"):
        AceMapDataModule(dataset_dir, margin_cache=cache)
    assert mc.cache_file(cache, dm.train_set.shards[0]) == files[0]


def test_footprint_feature_benchmark_reads_ace_at_its_own_poses(dataset_dir, tmp_path, monkeypatch):
    """``bench_footprint_features.py``: the ``ace`` features of a pose are ACE's own wheel and
    belly values at that pose (``Ace.wheel_height_bounds``), and the run scores every source."""
    import json
    import sys

    from benchmarks import bench_footprint_features as bench
    from mlnav.grid import CEILING_LAYER, Grid, heading_of_channel

    dm = AceMapDataModule(dataset_dir, augment=False)
    dm.setup("fit", progress=False)
    ace = dm.ace
    height, ceiling, _ = dm.val_set.read(0)
    grid = Grid(height, dm.resolution, layers={CEILING_LAYER: ceiling})
    fm = ace.filtered(grid)
    maps = bench.source_maps("ace", fm, height)
    rng = np.random.default_rng(0)
    for k in (0, 3):
        r0, r1, c0, c1 = ace.interior(k, *height.shape)
        rows, cols = rng.integers(r0, r1, 50), rng.integers(c0, c1, 50)
        wheel_off, belly_off = ace.heading_offsets[k]
        f = bench.gather("ace", maps, rows, cols, wheel_off, belly_off)
        x, y = grid.cell_to_world(rows, cols)
        poses = np.stack([x, y, np.full(50, heading_of_channel(k))], axis=1)
        z_lo, z_hi, belly, unknown = ace.wheel_height_bounds(grid, poses, fm)
        lo, hi = (z_lo - ace.rover.wheel_radius).T, (z_hi - ace.rover.wheel_radius).T
        ref = lo.mean(axis=1, keepdims=True)
        want = np.concatenate([lo - ref, hi - ref, belly.T - ref], axis=1) / bench.SCALE_M
        np.testing.assert_allclose(f[:, :-1], want, atol=1e-4)
        np.testing.assert_array_equal(f[:, -1], unknown)
    out = tmp_path / "features.json"
    argv = ["bench_footprint_features.py", "--dataset", str(dataset_dir), "--json", str(out)]
    argv += ["--train-crops", "3", "--val-crops", "2", "--per-heading", "200", "--hidden", "0"]
    argv += ["--epochs", "1"]
    monkeypatch.setattr(sys, "argv", argv)
    bench.main()
    figures = json.loads(out.read_text())
    rows = [f"{s}, wheels{b}" for s in bench.SOURCES for b in ("", " + belly")]
    assert set(figures) == {"machine", "poses_train", "poses_val", *rows}
    assert all(0.0 <= figures[r]["hidden_0"] <= 1.0 for r in rows)


def test_val_subset_benchmark_scores_blocks_and_spread_also_under_bf16(
    dataset_dir, tmp_path, monkeypatch
):
    """``bench_val_subset.py --bf16``: each subset's accuracy in float32 and under bfloat16
    autocast, the float32 figure equal to pixel_accuracy on the same pairs."""
    import json
    import sys

    from torch.utils.data import DataLoader, Subset

    from benchmarks import bench_val_subset
    from mlnav.data.datamodule import spread_indices
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import pixel_accuracy, train

    ckpt = train(train_cfg(dataset_dir, tmp_path / "run"))["best_checkpoint"]
    out = tmp_path / "subset.json"
    argv = ["bench_val_subset.py", "--checkpoint", ckpt, "--dataset", str(dataset_dir)]
    argv += ["--block", "2", "--blocks", "1", "--spread", "3", "--bf16", "--json", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    bench_val_subset.main()
    figures = json.loads(out.read_text())
    figures.pop("machine")
    assert set(figures) == {"block0_acc", "block0_acc_bf16", "spread_acc", "spread_acc_bf16"}
    assert all(0.0 <= v <= 1.0 for v in figures.values())
    dm = AceMapDataModule(dataset_dir)
    dm.setup("fit")
    module = HeuristicModule.load_from_checkpoint(ckpt, map_location="cpu")
    picks = spread_indices(len(dm.val_set), 3)
    want = pixel_accuracy(module, DataLoader(Subset(dm.val_set, picks), batch_size=1))
    assert figures["spread_acc"] == pytest.approx(want)


def refine_cfg(checkpoint, dataset_dir, out_dir, *extra):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(
            "refine",
            overrides=[
                f"checkpoint={checkpoint}",
                f"dataset_dir={dataset_dir}",
                f"out_dir={out_dir}",
                "train_crops=6",
                "epochs=3",
                "hidden=8",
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
    from mlnav.models.export import export_checkpoint, load_model_from_checkpoint
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.refine import refine
    from mlnav.models.train import pixel_accuracy, train
    from mlnav.planner.heuristic_onnx import OnnxHeuristic

    train(train_cfg(dataset_dir, tmp_path / "unet", "unet", "train.max_epochs=1"))
    src = tmp_path / "unet" / "best.ckpt"
    m = refine(refine_cfg(src, dataset_dir, tmp_path / "refined", "fraction=0.3"))
    assert m["refine_fit_poses"] > 0 and 0 < m["refine_tau"]
    assert (tmp_path / "refined" / "metrics.json").is_file()
    base = HeuristicModule.load_from_checkpoint(str(src), map_location="cpu").eval()
    refined = HeuristicModule.load_from_checkpoint(m["best_checkpoint"], map_location="cpu").eval()
    for k, v in base.state_dict().items():
        assert torch.equal(refined.state_dict()[k], v), k
    dm = AceMapDataModule(dataset_dir, batch_size=2, augment=False)
    dm.setup("fit", progress=False)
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
    assert model.refiner is not None
    assert OnnxHeuristic(tmp_path / "r.onnx", threads=1).metadata.model == "unet"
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
    # its cost per decided pose: the refined file against its U-Net alone, crop by crop
    from benchmarks import bench_refiner_cost

    argv = ["bench_refiner_cost.py", "--checkpoint", m["best_checkpoint"], "--dataset",
            str(dataset_dir), "--val-crops", "2", "--runs", "1",
            "--json", str(tmp_path / "c.json")]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    bench_refiner_cost.main()
    cost = json.loads((tmp_path / "c.json").read_text())
    with torch.no_grad():
        want = [int(ref.in_band(base(dm.val_set[i][0][None])).sum()) for i in range(2)]
    assert cost["poses"] == want and max(want) > 0 and cost["unet_median_ms"] > 0
    assert "µs × poses decided" in capsys.readouterr().out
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
    again = refine(refine_cfg(src, dataset_dir, tmp_path / "again", "fraction=0.3"))
    assert again["val_acc_pixel"] == m["val_acc_pixel"]  # seeded: the same fit
    twin = torch.load(again["best_checkpoint"], map_location="cpu", weights_only=False)
    for k, v in refined.state_dict().items():
        assert torch.equal(twin["state_dict"][k], v), k
    with pytest.raises(ValueError, match="already refined"):
        refine(refine_cfg(m["best_checkpoint"], dataset_dir, tmp_path / "again"))
    with pytest.raises(FileNotFoundError, match="train a U-Net"):
        refine(refine_cfg(tmp_path / "none.ckpt", dataset_dir, tmp_path / "none"))
    with pytest.raises(ValueError, match="max_poses must be a whole number ≥ 1"):
        refine(refine_cfg(src, dataset_dir, tmp_path / "capped", "max_poses=0"))
    assert not (tmp_path / "capped").exists()
    with pytest.raises(ValueError, match="fit the refiner on its best.ckpt"):
        train(train_cfg(dataset_dir, tmp_path / "no", "unet", "+model.kwargs.refine.tau=1"))
