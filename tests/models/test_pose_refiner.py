"""PoseRefiner: its window statistics at exact offsets, the band of poses it decides, ONNX."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from mlnav.models.components.pose_refiner import FEATURE_SCALE, PoseRefiner, refiner_geometry
from mlnav.models.components.refined_unet import RefinedUNet
from mlnav.models.factory import build_network
from tests.models import window_reference


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def default_ace():
    from mlnav.ace.ace import Ace, AceParams
    from mlnav.ace.rover import load_rover

    return Ace(load_rover(), AceParams(), 0.05)


def random_map(rng, shape, p_known, p_occluded):
    known = rng.random(shape) < p_known
    occluded = ~known & (rng.random(shape) < p_occluded)
    height = np.where(known, rng.normal(0, 0.15, shape), np.nan).astype(np.float32)
    ceiling = np.where(occluded, rng.normal(0.1, 0.2, shape), np.nan).astype(np.float32)
    return height, ceiling


@settings(max_examples=10, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    p_known=st.floats(0.6, 1.0),
    p_occluded=st.floats(0.0, 1.0),
)
def test_refiner_features_are_its_window_statistics_at_the_exact_offsets(seed, p_known, p_occluded):
    """Per interior pose (exactly ACE's interior): the wheel-window minima (with the occluded
    rules) and maxima and the belly-window maxima at the heading's wheel and belly cell
    offsets, relative to the mean wheel minimum, and the unknown flag of any window: a plain
    per-pose loop (tests/models/window_reference.py) on maps with measured, occluded (single
    cells, bridged, and 7-cell patches, whose inner cells no bridge reaches) and unknown
    cells; an unknown pose's heights are NaN."""
    from mlnav.heuristic_contract import InputNormalization

    ace = default_ace()
    geometry = refiner_geometry(ace)
    rng = np.random.default_rng(seed)
    size = 96
    height, ceiling = random_map(rng, (size, size), p_known, p_occluded)
    # unknown cells in one corner only: many poses' windows are all bounded (the rover
    # spans ~70 of the 96 cells, so a pose anywhere may reach the corner at some heading)
    unbounded = np.isnan(height) & np.isnan(ceiling)
    unbounded[: size // 4, : size // 4] = False
    height[unbounded] = rng.normal(0, 0.15, int(unbounded.sum()))
    # occluded patches wider than a bridge: their inner cells take the hole depth
    for r, c in rng.integers(size // 4, size - 8, (6, 2)):
        ceiling[r : r + 7, c : c + 7] = rng.normal(0.2, 0.2, (7, 7))
        height[r : r + 7, c : c + 7] = np.nan
    x_np = InputNormalization().apply(height, ceiling)
    value, known, occluded = window_reference.input_layers(x_np)
    x = torch.from_numpy(x_np)[None]
    refiner = PoseRefiner(**geometry, tau=1.0, center=0.7)
    z = torch.from_numpy(rng.normal(0, 2, (1, 8, size, size)).astype(np.float32))
    inside = refiner.interior(z).expand_as(z).reshape(-1)
    idx = torch.nonzero(inside).reshape(-1)
    idx = idx[torch.from_numpy(rng.choice(len(idx), 150, replace=False))]
    with torch.no_grad():
        got = refiner.pose_features(x, idx).numpy()
    kw, kb = geometry["wheel_window"], geometry["belly_window"]
    rules = (geometry["bridges"], geometry["hole_depth"])
    wheel_cache: dict = {}
    belly_cache: dict = {}

    def wheel(r, c):
        if (r, c) not in wheel_cache:
            wheel_cache[r, c] = window_reference.wheel_window(
                value, known, occluded, r, c, kw, *rules
            )
        return wheel_cache[r, c]

    def belly(r, c):
        if (r, c) not in belly_cache:
            belly_cache[r, c] = window_reference.belly_window(value, known, occluded, r, c, kb)
        return belly_cache[r, c]

    n_known = 0
    for row, i in zip(got, idx.tolist(), strict=True):
        k, r, c = np.unravel_index(i, (8, size, size))
        r0, r1, c0, c1 = ace.interior(k, size, size)
        assert r0 <= r < r1 and c0 <= c < c1
        wheels, bellies = ace.heading_offsets[k]
        w = [wheel(r + dr, c + dc) for dr, dc in wheels.tolist()]
        b = [belly(r + dr, c + dc) for dr, dc in bellies.tolist()]
        unknown = any(u for *_, u in w) or any(u for _, u in b)
        assert row[-1] == float(unknown)
        if unknown:  # the refiner fails the pose whatever its heights: they are NaN
            assert np.isnan(row[:-1]).all()
            continue
        lo = np.array([m for m, _, _ in w])
        ref = lo.mean()
        want = np.concatenate([lo - ref, [t - ref for _, t, _ in w], [t - ref for t, _ in b]])
        np.testing.assert_allclose(row[:-1], want * FEATURE_SCALE, atol=2e-5)
        n_known += 1
    assert n_known > 20  # the draws leave enough poses with every window bounded


def test_refiner_geometry_of_the_paper_rover():
    """Perseverance at 0.05 m/cell: a 13-cell wheel window (the footprint at 45°,
    (0.263 + 0.165) / √2 = 0.303 m, + 0.02 m margin = 0.323 m ≤ 6.5 cells), ACE's 13-cell
    belly window, ACE's wheel reach, and bridges of 1 and 2 cells (d = 0.085 and 0.135 m ≤
    0.165 m: sags 0.263 − √(0.263² − d²) = 1.4 and 3.8 cm)."""
    ace = default_ace()
    g = refiner_geometry(ace)
    assert g["wheel_window"] == 13
    assert g["belly_window"] == 2 * ace.footprint.belly_half + 1 == 13
    assert g["wheel_reach"] == ace.footprint.reach
    assert [r for r, _ in g["bridges"]] == [1, 2]
    np.testing.assert_allclose([s for _, s in g["bridges"]], [0.0142, 0.0375], atol=1e-4)
    assert g["hole_depth"] == pytest.approx(0.10)


def small_geometry(seed=0) -> dict:
    """A made-up rover for a 64² crop: 6 wheels and 4 belly windows within 7 cells, drawn per
    heading (any offsets are valid), 3- and 5-cell windows."""
    rng = np.random.default_rng(seed)
    return {
        "wheel_offsets": rng.integers(-7, 8, (8, 6, 2)).tolist(),
        "belly_offsets": rng.integers(-4, 5, (8, 4, 2)).tolist(),
        "wheel_window": 3,
        "belly_window": 5,
        "bridges": [[1, 0.01]],
        "hole_depth": 0.1,
        "hidden": 6,
    }


def small_refiner(tau=0.5, center=0.3, seed=0) -> PoseRefiner:
    torch.manual_seed(seed)
    refiner = PoseRefiner(**small_geometry(seed), tau=tau, center=center).eval()
    with torch.no_grad():
        refiner.feature_mean.uniform_(-0.2, 0.2)
        refiner.feature_std.uniform_(0.5, 2.0)
    return refiner


def small_input(seed=1, size=64):
    from mlnav.heuristic_contract import InputNormalization

    height, ceiling = random_map(np.random.default_rng(seed), (size, size), 0.85, 0.5)
    return torch.from_numpy(InputNormalization().apply(height, ceiling))[None]


def test_refiner_decides_the_band_and_keeps_every_other_logit():
    """Inside the band (|z − center| < tau, interior): the MLP's logit for that pose's
    features; everywhere else the U-Net's logit, bit for bit."""
    refiner = small_refiner()
    x = small_input()
    z = torch.randn(1, 8, 64, 64) * 1.5
    with torch.no_grad():
        out = refiner(x, z)
        band = refiner.in_band(z)
        idx = torch.nonzero(band.reshape(-1)).reshape(-1)
        want = refiner.decide(refiner.pose_features(x, idx))
    assert 0 < band.sum() < band.numel() / 2
    assert torch.equal(refiner.selected(z), idx)  # searched in the interiors' box only
    assert torch.equal(out[~band], z[~band])
    torch.testing.assert_close(out.reshape(-1)[idx], want)
    # the margin rows/cols: 7 cells plus the window's half (2 for the 5-cell belly) at most
    assert not band[..., :2, :].any() and not band[..., -2:, :].any()


@pytest.mark.parametrize("cap", [1, 40, 10**6])
def test_a_capped_refiner_decides_the_bands_nearest_poses_crop_by_crop(cap):
    """max_poses: per crop, the min(cap, band) poses of the band nearest the decision are
    decided, the rest of the band keeps the U-Net's logits; an uncapped twin decides the same
    values on them; the cap's edge is part of near_edge."""
    refiner = small_refiner()
    capped = small_refiner()
    capped.max_poses = cap
    x = torch.cat([small_input(1), small_input(2)])
    z = torch.randn(2, 8, 64, 64) * 1.5
    with torch.no_grad():
        band = refiner.in_band(z)
        full, out = refiner(x, z), capped(x, z)
    d = (z - refiner.center).abs()
    for b in range(2):
        n = int(band[b].sum())
        assert n > 40  # the band holds more than the middle cap
        kept = torch.zeros_like(band[b])
        order = torch.argsort(d[b][band[b]])[: min(cap, n)]
        kept.view(-1)[torch.nonzero(band[b].reshape(-1)).reshape(-1)[order]] = True
        torch.testing.assert_close(out[b][kept], full[b][kept], rtol=1e-5, atol=1e-5)
        assert torch.equal(out[b][~kept], z[b][~kept])
    with torch.no_grad():
        idx = capped.selected(z)
        edge = capped.near_edge(z, 1e-9)
    assert len(idx) == sum(min(cap, int(band[b].sum())) for b in range(2))
    if cap < int(band[0].sum()):  # the cap-th nearest pose lies on the cap's edge
        nearest = torch.sort(d[0][band[0]]).values[cap - 1]
        assert bool(edge[0][band[0] & (d[0] == nearest)].all())


@pytest.mark.parametrize("belly_window", [3, 5])
def test_refiner_reads_the_unets_morph_channels_as_its_own(belly_window):
    """A U-Net whose morph features include the wheel window hands the refiner their max and
    unknown flag: the refined logits are bit for bit those of a refiner that computes every
    filter itself."""
    geometry = {**small_geometry(), "belly_window": belly_window}
    refine = {**geometry, "tau": 0.6, "center": 0.0}
    torch.manual_seed(0)
    model = build_network("unet", {"base_channels": 4, "depth": 2, "morph_kernels": [5, 3]}, refine)
    model.eval()
    assert isinstance(model, RefinedUNet) and model._wheel_channel == 6  # the 3-cell block
    x = torch.cat([small_input(seed) for seed in range(2)])
    with torch.no_grad():
        z = model.unet(x)
        alone = model.refiner(x, z)
        out = model(x)
    assert int(model.refiner.in_band(z).sum()) > 100
    assert torch.equal(out, alone)
    plain = build_network("unet", {"base_channels": 4, "depth": 2, "morph_kernels": []}, refine)
    assert plain._wheel_channel is None  # no such filter: the refiner computes its own


def test_bad_max_poses_is_refused():
    with pytest.raises(ValueError, match="max_poses must be a whole number ≥ 1"):
        PoseRefiner(**small_geometry(), tau=0.5, max_poses=0)


def test_refined_unet_exports_with_parity_also_when_no_pose_is_decided(tmp_path):
    """A U-Net with a refiner exports (NonZero, Gather, ScatterElements) and ONNX Runtime
    gives torch's logits within 1e-4, with poses decided and with none (a band far from every
    logit); the file has no H × W constant."""
    import onnx
    from onnx import numpy_helper

    from mlnav.heuristic_contract import HEADING_CONVENTION, HeuristicMetadata, InputNormalization
    from mlnav.models.export import check_parity, export_onnx

    meta = HeuristicMetadata(
        resolution=0.05,
        crop_size=64,
        model="unet",
        normalization=InputNormalization(),
        dataset_hash="test",
        code_version="test",
        heading_convention=HEADING_CONVENTION,
    )
    geometry = small_geometry()
    x = torch.cat([small_input(seed) for seed in range(3)]).numpy()
    for center, decided, cap in ((0.0, True, None), (0.0, True, 50), (1e4, False, 50)):
        torch.manual_seed(0)
        refine = {**geometry, "tau": 0.4, "center": center, "max_poses": cap}
        model = build_network("unet", {"base_channels": 4, "depth": 2}, refine).eval()
        with torch.no_grad():
            base = model.unet(torch.from_numpy(x))
            n_band = int(model.refiner.in_band(base).sum())
        assert (n_band > 0) == decided
        path = export_onnx(model, tmp_path / f"r{center}_{cap}.onnx", input_size=64, metadata=meta)
        assert check_parity(model, path, x) <= 1e-4
        if cap is not None and decided:
            assert n_band > 3 * cap  # three crops, each capped
            assert "TopK" in {n.op_type for n in onnx.load(str(path)).graph.node}
    graph = onnx.load(str(path)).graph
    ops = {n.op_type for n in graph.node}
    assert {"NonZero", "ScatterElements"} <= ops
    tensors = [numpy_helper.to_array(t) for t in graph.initializer]
    assert not [t.shape for t in tensors if t.shape[-2:] == (64, 64)]


def test_bad_refiner_config_is_refused_with_the_fix():
    geometry = refiner_geometry(default_ace())
    with pytest.raises(ValueError, match="tau > 0"):
        PoseRefiner(**geometry, tau=0.0)
    with pytest.raises(ValueError, match="6 .* wheel offsets for each of 8 headings"):
        PoseRefiner(**{**geometry, "wheel_offsets": geometry["wheel_offsets"][:7]}, tau=1.0)
    with pytest.raises(ValueError, match="pipelines.refine writes these arguments"):
        build_network("unet", {"base_channels": 4, "depth": 2}, {"tau": 1.0})
    with pytest.raises(ValueError, match="a pose refiner follows a U-Net, not segnet"):
        build_network("segnet", {"base_channels": 4, "depth": 2}, {**geometry, "tau": 1.0})
    assert not isinstance(build_network("unet", {"base_channels": 4, "depth": 2}), RefinedUNet)
