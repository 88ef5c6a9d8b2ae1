"""Architecture contract: one shared base class, one small subclass per model (smp habit).

Every model maps (B, 3, H, W) float32 → (B, 8, H, W) float32 logits, names the padding fix
for a bad input size, is reproducible from a seed, and can overfit one fixed batch (the
cheapest check that gradients reach every layer and the output can take any value per cell).
"""

from __future__ import annotations

import inspect
import time
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np
import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf

from mlnav.heuristic_contract import N_INPUT_CHANNELS, N_OUTPUT_CHANNELS
from mlnav.models.components.segnet import max_unpool2x2
from mlnav.models.factory import MODEL_NAMES, _registry, build_model

CONF_MODEL = Path(__file__).resolve().parents[2] / "conf" / "model"
DEPLOYED_SIZE = 320  # cells of the rover-centric crop the planner feeds the network
SIZE_BUDGET_MB = 13.0  # fp32 weights at the conf defaults (paper's U-Net: 130 MB)


# The tests are sized for a 2-core machine, but run on one thread: with 2 OpenMP threads a
# UNet overfit slows down several-fold whenever another process shares the cores (each
# parallel region waits for the descheduled thread).
TORCH_THREADS = 1


@pytest.fixture(autouse=True)
def torch_threads():
    """Fix the thread count for every test; restore the caller's setting after."""
    before = torch.get_num_threads()
    torch.set_num_threads(TORCH_THREADS)
    yield
    torch.set_num_threads(before)


def fixed_batch(
    n: int = 2, size: int = 64, block: int = 16, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """A height-like input (n, 3, size, size) and random binary targets (n, 8, size, size).

    Input as ``InputNormalization`` makes it: smooth relief plus small roughness in channel 0
    (0 where unknown, a ceiling above the relief where occluded), a known mask with ~10%
    unknown cells in channel 1, the occluded half of those in channel 2. Targets are random
    bits constant on ``block``×``block`` cells: PSPNet's logits are a bilinear ×8 upsample,
    so per-cell i.i.d. bits would be out of its reach, and real ACE failure maps are coherent
    over the rover's footprint (~40 cells) anyway.
    """
    g = torch.Generator().manual_seed(seed)
    coarse = torch.randn(n, 1, size // 16, size // 16, generator=g)
    height = F.interpolate(coarse, size=(size, size), mode="bicubic", align_corners=False)
    height = height + 0.1 * torch.randn(n, 1, size, size, generator=g)
    known = (torch.rand(n, 1, size, size, generator=g) > 0.1).float()
    occluded = (1 - known) * (torch.rand(n, 1, size, size, generator=g) > 0.5).float()
    value = torch.where(occluded > 0, height + 0.2, height * known)
    x = torch.cat([value.clamp(-4.0, 4.0), known, occluded], dim=1)
    bits = torch.rand(n, N_OUTPUT_CHANNELS, size // block, size // block, generator=g) < 0.5
    y = F.interpolate(bits.float(), scale_factor=block, mode="nearest")
    return x, y


def n_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def conf_entry(name: str) -> dict[str, Any]:
    return OmegaConf.to_container(OmegaConf.load(CONF_MODEL / f"{name}.yaml"), resolve=True)


class ModelContract:
    """Shared tests; subclasses set the model name and small, fast kwargs."""

    name: ClassVar[str]
    small_kwargs: ClassVar[dict[str, Any]]
    overfit_lr: ClassVar[float] = 1e-2
    overfit_max_steps: ClassVar[int]

    def build(self, seed: int = 0, **overrides: Any) -> nn.Module:
        torch.manual_seed(seed)
        return build_model(self.name, **{**self.small_kwargs, **overrides})

    @pytest.mark.parametrize("size", [64, DEPLOYED_SIZE])
    def test_output_shape_and_dtype(self, size):
        model = self.build().eval()
        x = torch.randn(1, N_INPUT_CHANNELS, size, size)
        with torch.no_grad():
            y = model(x)
        assert y.shape == (1, N_OUTPUT_CHANNELS, size, size)
        assert y.dtype == torch.float32
        assert torch.isfinite(y).all()

    def test_bad_input_size_names_the_padding(self):
        model = self.build().eval()
        d = model.required_divisor
        assert isinstance(d, int) and 256 % d == 0  # so 250 always pads to 256
        with (
            torch.no_grad(),
            pytest.raises(
                ValueError, match=f"input 250×250 is not divisible by {d}; pad to 256×256"
            ),
        ):
            model(torch.zeros(1, N_INPUT_CHANNELS, 250, 250))
        with pytest.raises(
            ValueError, match=f"input 64×250 is not divisible by {d}; pad to 64×256"
        ):
            model.check_input_size(64, 250)
        model.check_input_size(256, 64)  # multiples pass

    def test_parameter_count_at_conf_defaults(self, record_property):
        entry = conf_entry(self.name)
        torch.manual_seed(0)
        model = build_model(entry["name"], **entry["kwargs"])
        count = n_params(model)
        size_mb = 4 * count / 1e6
        record_property("params", count)
        print(f"\n{self.name} {entry['kwargs']}: {count:,} params, {size_mb:.2f} MB fp32")
        assert size_mb <= SIZE_BUDGET_MB

    def test_conf_entry_matches_constructor_defaults(self):
        # One source of truth for the defaults: the constructor's must equal the conf's.
        entry = conf_entry(self.name)
        assert set(entry) == {"name", "kwargs"} and entry["name"] == self.name
        params = inspect.signature(_registry()[self.name]).parameters
        for key, value in entry["kwargs"].items():
            default = params[key].default
            assert (list(default) if isinstance(default, tuple) else default) == value, key

    def test_every_parameter_gets_a_gradient(self):
        # At the conf defaults: parameters that never train would inflate the reported size
        # and trip DDP's unused-parameter check.
        entry = conf_entry(self.name)
        model = build_model(entry["name"], **entry["kwargs"]).train()
        model(fixed_batch()[0]).square().mean().backward()
        unused = [k for k, p in model.named_parameters() if p.grad is None]
        assert not unused, unused[:5]

    def test_deterministic_with_fixed_seed(self):
        a, b = self.build(seed=7).eval(), self.build(seed=7).eval()
        for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
            assert ka == kb and torch.equal(va, vb), ka
        x, _ = fixed_batch(n=1)
        with torch.no_grad():
            assert torch.equal(a(x), b(x))
        other = self.build(seed=8)
        assert not all(
            torch.equal(p, q) for p, q in zip(a.parameters(), other.parameters(), strict=True)
        )

    def test_overfits_one_fixed_batch(self, record_property):
        model = self.build().train()
        x, y = fixed_batch()
        optimizer = torch.optim.Adam(model.parameters(), lr=self.overfit_lr)
        loss_fn = nn.BCEWithLogitsLoss()
        start = time.perf_counter()
        losses = []
        for _ in range(self.overfit_max_steps):
            optimizer.zero_grad()
            loss = loss_fn(model(x), y)
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
            if losses[-1] <= 0.1 * losses[0]:
                break
        seconds = time.perf_counter() - start
        record_property("overfit_steps", len(losses))
        print(
            f"\n{self.name}: loss {losses[0]:.3f} → {losses[-1]:.3f} in {len(losses)} steps, {seconds:.1f} s"
        )
        assert losses[-1] <= 0.1 * losses[0], losses[:: max(1, len(losses) // 10)]


class TestUNet(ModelContract):
    name = "unet"
    small_kwargs: ClassVar[dict[str, Any]] = {"base_channels": 8, "depth": 3}
    overfit_max_steps = 300  # reaches 10% in ~135 steps

    def test_stride_2_input_keeps_every_cell(self):
        # Two inputs with the same 2×2 block means: a one-cell peak moved within its block.
        # Average pooling could not tell them apart; space-to-depth can (ACE's maxima can).
        torch.manual_seed(0)
        # Without the morph features, whose max filters see the peak move either way.
        model = self.build(input_stride=2, morph_kernels=()).eval()
        a = torch.zeros(1, N_INPUT_CHANNELS, 64, 64)
        b = a.clone()
        a[0, 0, 20, 20] = 1.0
        b[0, 0, 21, 21] = 1.0
        with torch.no_grad():
            ya, yb = model(a), model(b)
        assert ya.shape == (1, 8, 64, 64)
        assert not torch.allclose(ya, yb, atol=1e-6)

    def test_shuffled_head_gives_each_cell_its_own_logit(self):
        # Depth-to-space: the 4 cells of one working-grid cell come from 4 head channels, so
        # neighbouring cells' logits are not tied by interpolation. Bias one of the 4 groups:
        # exactly one cell in each 2×2 block moves.
        model = self.build(input_stride=2).eval()
        x = torch.randn(1, N_INPUT_CHANNELS, 32, 32)
        with torch.no_grad():
            before = model(x)
            model.head.bias[3::4] += 5.0  # sub-cell (1, 1) of every block, all 8 headings
            moved = (model(x) - before).abs() > 1e-3
        assert moved[..., 1::2, 1::2].all()
        assert not moved[..., 0::2, :].any() and not moved[..., :, 0::2].any()

    def test_stride_1_is_the_classic_unet(self):
        model = self.build(input_stride=1).eval()
        assert model.stem[0].in_channels == N_INPUT_CHANNELS + 3  # no space-to-depth
        assert model.head.out_channels == N_OUTPUT_CHANNELS and model.required_divisor == 8
        with torch.no_grad():
            assert model(torch.zeros(1, N_INPUT_CHANNELS, 32, 32)).shape == (1, 8, 32, 32)

    def test_morph_features_add_a_stem_input_and_train(self):
        model = self.build(morph_kernels=[11]).train()
        assert model.stem[0].in_channels == (N_INPUT_CHANNELS + 3) * 4  # stride 2 shuffle
        x, y = fixed_batch()
        loss = nn.BCEWithLogitsLoss()(model(x), y)
        loss.backward()
        assert all(p.grad is not None for p in model.parameters())

    def test_logits_and_morph_are_one_pass(self):
        # What a RefinedUNet reads: the forward's logits and the morph filters' output.
        model = self.build(morph_kernels=[5, 11]).eval()
        x, _ = fixed_batch(n=1)
        with torch.no_grad():
            logits, morph = model.logits_and_morph(x)
            assert torch.equal(logits, model(x)) and torch.equal(morph, model.morph(x))
        assert model.morph.first_channel(11) == N_INPUT_CHANNELS + 3
        assert model.morph.first_channel(7) is None

    def test_widths_set_the_levels_and_bad_widths_are_named(self):
        model = self.build(widths=[16, 16, 48, 64])
        assert model.widths == [16, 16, 48, 64] and model.head.in_channels == 16
        assert [d[1][3].out_channels for d in model.downs] == [16, 48, 64]
        with pytest.raises(ValueError, match="depth \\+ 1 = 4 positive channel counts"):
            self.build(widths=[16, 32])

    def test_removed_options_are_named_with_the_valid_ones(self):
        with pytest.raises(ValueError, match="has no up_mode; valid: in_channels, "):
            self.build(up_mode="bilinear")


@pytest.mark.parametrize("s", [2, 3])
def test_space_to_depth_conv_is_unshuffle_then_conv(s):
    """The U-Net's stem: one strided conv of the cells computes what the 3 × 3 conv of the
    space-to-depth input does (the export has no space-to-depth copy)."""
    from mlnav.models.components.unet import space_to_depth_conv

    torch.manual_seed(s)
    conv = nn.Conv2d(5 * s * s, 7, 3, padding=1)
    x = torch.randn(2, 5, 4 * s, 6 * s)
    with torch.no_grad():
        want = conv(F.pixel_unshuffle(x, s))
        got = space_to_depth_conv(x, conv, s)
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("s", [2, 3])
@pytest.mark.parametrize("bias", [True, False])
@pytest.mark.parametrize("groups", [1, 2])
def test_conv_depth_to_space_is_conv_then_shuffle(s, bias, groups):
    """The U-Net's head (and, grouped, the footprint correction's output): one transposed
    conv (and the bias that repeats every s cells) computes the 1 × 1 conv then
    depth-to-space, gradients included."""
    from mlnav.models.components.unet import conv_depth_to_space

    torch.manual_seed(s)
    conv = nn.Conv2d(6, 4 * s * s, 1, bias=bias, groups=groups)
    if bias:
        nn.init.normal_(conv.bias)  # every sub-cell's bias differs
    y = torch.randn(2, 6, 3, 5, requires_grad=True)
    want = F.pixel_shuffle(conv(y), s)
    got = conv_depth_to_space(y, conv.weight, conv.bias, s, groups)
    assert got.shape == (2, 4, 3 * s, 5 * s)
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)
    g = torch.randn_like(want)
    grads_want = torch.autograd.grad(want, [y, *conv.parameters()], g)
    grads_got = torch.autograd.grad(got, [y, *conv.parameters()], g)
    for a, b in zip(grads_got, grads_want, strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


def _square(a: np.ndarray, k: int, op, border: float = 0) -> np.ndarray:
    """cv2 ``op`` (dilate: max, erode: min) over k × k windows; off-map cells are ``border``."""
    return op(
        a, np.ones((k, k), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=float(border)
    )


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    k=st.sampled_from([3, 5, 11]),
    p_known=st.floats(0.0, 1.0),
)
def test_morph_features_are_masked_window_statistics(seed, k, p_known):
    """Per k × k window: max of height-or-ceiling over measured and occluded cells, min over
    measured cells (0 where the window has none), and whether an unknown, unoccluded cell is
    in it: cv2's dilate and erode with the same masks."""
    from mlnav.models.components.morph import MorphFeatures

    rng = np.random.default_rng(seed)
    known = rng.random((24, 20)) < p_known
    occluded = ~known & (rng.random((24, 20)) < 0.5)
    value = np.where(known | occluded, rng.normal(0, 1, (24, 20)), 0).astype(np.float32)
    x = torch.from_numpy(np.stack([value, known, occluded]).astype(np.float32))[None]
    with torch.no_grad():
        f = MorphFeatures([k])(x)[0].numpy()
    assert f.shape == (6, 24, 20)
    np.testing.assert_array_equal(f[:3], x[0].numpy())
    big = np.float32(1e3)
    top = _square(np.where(known | occluded, value, -big), k, cv2.dilate, -big)
    bottom = _square(np.where(known, value, big), k, cv2.erode, big)
    np.testing.assert_array_equal(f[3], np.where(top > -big / 2, top, 0))
    np.testing.assert_array_equal(f[4], np.where(bottom < big / 2, bottom, 0))
    np.testing.assert_array_equal(
        f[5], _square((~known & ~occluded).astype(np.uint8), k, cv2.dilate)
    )


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    p_known=st.floats(0.3, 1.0),
    p_occluded=st.floats(0.0, 1.0),
)
def test_morph_min_with_occluded_rules_is_the_per_cell_reference(seed, p_known, p_occluded):
    """With occluded rules (Perseverance's bridges at 0.05 m/cell, 0.10 m hole depth) the min
    channel is the per-cell reference (tests/models/window_reference.py: bridged occluded
    cells, the hole depth for the others, 0 where a window has no measured cell) on maps with
    measured, occluded and unknown cells; the max and flag are unchanged."""
    from mlnav.ace.rover import load_rover
    from mlnav.heuristic_contract import InputNormalization
    from mlnav.models.components.morph import MorphFeatures, bridge_sags
    from tests.models import window_reference

    rover = load_rover()
    bridges = bridge_sags(2, 0.05, rover.wheel_radius, rover.wheel_width)
    assert [r for r, _ in bridges] == [1, 2]  # both rules exist at this resolution
    rng = np.random.default_rng(seed)
    shape = (22, 20)
    known = rng.random(shape) < p_known
    occluded = ~known & (rng.random(shape) < p_occluded)
    height = np.where(known, rng.normal(0, 0.3, shape), np.nan).astype(np.float32)
    ceiling = np.where(occluded, rng.normal(0.2, 0.3, shape), np.nan).astype(np.float32)
    x_np = InputNormalization().apply(height, ceiling)
    x = torch.from_numpy(x_np)[None]
    k = 7
    with torch.no_grad():
        f = MorphFeatures([k], (bridges, 0.10))(x)[0].numpy()
        plain = MorphFeatures([k])(x)[0].numpy()
    value, known_in, occluded_in = window_reference.input_layers(x_np)
    want = np.zeros(shape)
    for r in range(shape[0]):
        for c in range(shape[1]):
            bottom = window_reference.wheel_window(
                value, known_in, occluded_in, r, c, k, bridges, 0.10
            )[0]
            want[r, c] = 0.0 if bottom is None else bottom
    np.testing.assert_allclose(f[4], want, atol=1e-6)
    np.testing.assert_array_equal(f[[0, 1, 2, 3, 5]], plain[[0, 1, 2, 3, 5]])
    if not occluded.any():
        np.testing.assert_array_equal(f[4], plain[4])


@pytest.mark.parametrize("rho", [1, 2, 3, 5])
def test_disk_max_is_the_max_over_the_disk(rho):
    """_disk_max (a union of centred rectangles, max pools) equals the max over the offsets
    dr² + dc² ≤ rho², cell by cell, off-map cells left out, at the map's edges too."""
    from mlnav.models.components.morph import _disk_max

    x = torch.randn(1, 1, 13, 17)
    h, w = x.shape[-2:]
    want = torch.full_like(x, -float("inf"))
    disk = [(dr, dc) for dr in range(-rho, rho + 1) for dc in range(-rho, rho + 1)]
    for dr, dc in [(dr, dc) for dr, dc in disk if dr * dr + dc * dc <= rho * rho]:
        r0, r1 = max(-dr, 0), h - max(dr, 0)  # the rows whose tap r + dr lies on the map
        c0, c1 = max(-dc, 0), w - max(dc, 0)
        tap = torch.full_like(x, -float("inf"))
        tap[..., r0:r1, c0:c1] = x[..., r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        want = torch.maximum(want, tap)
    assert torch.equal(_disk_max(x, rho), want)


@pytest.mark.parametrize("bad", [[4], [1], [11, 8]])
def test_bad_morph_kernel_names_the_rule(bad):
    with pytest.raises(ValueError, match="odd and ≥ 3"):
        build_model("unet", base_channels=4, depth=2, morph_kernels=bad)


class TestSegNet(ModelContract):
    name = "segnet"
    small_kwargs: ClassVar[dict[str, Any]] = {"base_channels": 8, "depth": 3}
    overfit_max_steps = 350  # reaches 10% in ~190 steps

    def test_unpool_equals_max_unpool2d(self):
        values, indices = nn.MaxPool2d(2, stride=2, return_indices=True)(torch.randn(3, 5, 16, 12))
        assert torch.equal(
            max_unpool2x2(values, indices), nn.MaxUnpool2d(2, stride=2)(values, indices)
        )


class SmpContract(ModelContract):
    def test_pretrained_weights_are_refused(self):
        with pytest.raises(ValueError, match="must be None"):
            self.build(encoder_weights="imagenet")

    def test_returns_raw_logits(self):
        # Logits, not probabilities: some values fall outside [0, 1] for a random input.
        with torch.no_grad():
            y = self.build().eval()(3.0 * torch.randn(1, N_INPUT_CHANNELS, 64, 64))
        assert (y < 0).any() or (y > 1).any()


class TestDeepLabV3Plus(SmpContract):
    name = "deeplabv3plus"
    # Dropout off so the fixed-batch loss is a deterministic function of the weights.
    small_kwargs: ClassVar[dict[str, Any]] = {"decoder_channels": 32, "decoder_aspp_dropout": 0.0}
    overfit_max_steps = 120  # reaches 10% in ~50 steps


class TestPSPNet(SmpContract):
    name = "pspnet"
    small_kwargs: ClassVar[dict[str, Any]] = {"psp_out_channels": 64, "psp_dropout": 0.0}
    overfit_max_steps = 120  # reaches 10% in ~30 steps


def test_every_model_has_a_test_class_and_a_conf_file():
    tested = {cls.name for cls in (TestUNet, TestSegNet, TestDeepLabV3Plus, TestPSPNet)}
    assert tested == set(MODEL_NAMES) == set(_registry())
    assert {p.stem for p in CONF_MODEL.glob("*.yaml")} == set(MODEL_NAMES)


def test_unknown_model_name_lists_the_valid_ones():
    with pytest.raises(ValueError, match="unknown model 'unet3'") as err:
        build_model("unet3")
    for name in MODEL_NAMES:
        assert name in str(err.value)
