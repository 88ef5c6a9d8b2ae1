"""ONNX export and the planner-side loader: parity torch ↔ onnxruntime for every architecture,
metadata round trip, refusal of files made for another map, checkpoint → ONNX → planner."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
import torch.nn as nn

from mlnav.heuristic_contract import (
    HEADING_CONVENTION,
    N_INPUT_CHANNELS,
    HeuristicLoadError,
    HeuristicMetadata,
    HeuristicMismatchError,
    InputNormalization,
)
from mlnav.models.export import (
    ExportError,
    ParityError,
    check_parity,
    export_checkpoint,
    export_onnx,
    load_model_from_checkpoint,
    random_heights,
)
from mlnav.models.factory import build_model
from mlnav.planner.heuristic_onnx import OnnxHeuristic

ROOT = Path(__file__).resolve().parents[2]
S = 64  # export size of the fast tests; the deployment size 320 has one test below
TOL = 1e-4

# Small variants of each architecture: the export path (operators) is the conf models', the
# weights are few so that a test exports in seconds.
SMALL_KWARGS = {
    "unet": {"base_channels": 4, "depth": 2},
    "segnet": {"base_channels": 4, "depth": 2},
    "deeplabv3plus": {"decoder_channels": 16},
    "pspnet": {"psp_out_channels": 16},
}


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """Torch eager on one thread here: beside another process (xdist's second worker), two
    OpenMP threads on two cores wait on each other and a forward can take a hundred times as
    long."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def small_model(name: str, seed: int = 0) -> nn.Module:
    """Architecture ``name``, eval mode, with non-trivial BatchNorm statistics."""
    torch.manual_seed(seed)
    model = build_model(name, **SMALL_KWARGS[name])
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):  # fresh stats (0, 1) would hide a BN export bug
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
    return model.eval()


def heights(n: int, size: int = S, seed: int = 0) -> np.ndarray:
    """(n, size, size) relative heights (m): ±0.5 m relief, 10 % unknown (NaN)."""
    rng = np.random.default_rng(seed)
    h = rng.normal(0.0, 0.5, (n, size, size)).astype(np.float32)
    h[rng.random(h.shape) < 0.1] = np.nan
    return h


def meta(name: str = "tiny", size: int = S, resolution: float = 0.05, **kw) -> HeuristicMetadata:
    return HeuristicMetadata(
        resolution=resolution,
        crop_size=size,
        model=name,
        normalization=InputNormalization(height_scale=0.5, clip=3.0),
        dataset_hash="d41d8cd9",
        code_version="abc123",
        **kw,
    )


def torch_logits(model: nn.Module, norm: InputNormalization, height: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return model(torch.from_numpy(norm.apply(height)[None])).numpy()[0]


def props_of(path: Path) -> dict[str, str]:
    return {p.key: p.value for p in onnx.load(str(path)).metadata_props}


def rewrite_props(src: Path, dst: Path, drop=(), **changes: str) -> Path:
    proto = onnx.load(str(src))
    kept = [(p.key, p.value) for p in proto.metadata_props if p.key not in drop]
    del proto.metadata_props[:]
    for k, v in kept:
        proto.metadata_props.add(key=k, value=changes.get(k.removeprefix("mlnav."), v))
    onnx.save(proto, str(dst))
    return dst


class Tiny(nn.Module):
    """(B, 3, H, W) → (B, 8, H, W): conv + BN + ReLU + conv, exports in milliseconds."""

    def __init__(self) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(N_INPUT_CHANNELS, 4, 3, padding=1),
            nn.BatchNorm2d(4),
            nn.ReLU(),
            nn.Conv2d(4, 8, 1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[nn.Module, Path]:
    torch.manual_seed(0)
    model = Tiny().eval()
    path = tmp_path_factory.mktemp("tiny") / "tiny.onnx"
    # legacy: the fast exporter, for the tests of the file format and the loader's checks
    export_onnx(model, path, input_size=S, metadata=meta(), exporter="legacy")
    return model, path


# --- every architecture -------------------------------------------------------------------
class ArchitectureExport:
    """Shared checks; one subclass per architecture (segmentation_models_pytorch habit)."""

    name: str

    def test_auto_export_parity_metadata_and_loader(self, tmp_path):
        model = small_model(self.name)
        md = meta(self.name)
        path = export_onnx(model, tmp_path / "h.onnx", input_size=S, metadata=md)
        assert props_of(path)["mlnav.exporter"] == "dynamo"  # auto's first choice works
        x = md.normalization.apply(heights(2))
        assert check_parity(model, path, x) <= TOL

        h = OnnxHeuristic(path, threads=1, expected_resolution=0.05, expected_crop_size=S)
        assert h.metadata == md  # round trip through metadata_props, every field
        crop = heights(1, seed=7)[0]
        logits = h.predict_logits(crop)
        assert logits.shape == (8, S, S) and logits.dtype == np.float32
        # the loader applies the stored normalization (height_scale 0.5, clip 3), as training did
        np.testing.assert_allclose(logits, torch_logits(model, md.normalization, crop), atol=TOL)
        p = h.predict_proba(crop)
        np.testing.assert_allclose(p, 1 / (1 + np.exp(-logits.astype(np.float64))), atol=1e-6)


class TestUNet(ArchitectureExport):
    name = "unet"


class TestSegNet(ArchitectureExport):
    name = "segnet"


class TestDeepLabV3Plus(ArchitectureExport):
    name = "deeplabv3plus"


class TestPSPNet(ArchitectureExport):
    name = "pspnet"


# What AUTO_ORDER's comment says of the legacy exporter (deeplabv3plus works too: slow, left out).
@pytest.mark.parametrize(
    "name, works",
    [
        ("unet", True),
        ("segnet", True),  # its unpooling is a scatter, not nn.MaxUnpool2d
        ("pspnet", False),  # adaptive pooling to 3 and 6 bins of an 8×8 map (64 / 2**3)
    ],
)
def test_legacy_exporter(tmp_path, name, works):
    model = small_model(name)
    target = tmp_path / "h.onnx"
    if works:
        export_onnx(model, target, input_size=S, metadata=meta(), exporter="legacy")
        assert check_parity(model, target, meta().normalization.apply(heights(1))) <= TOL
    else:
        with pytest.raises(
            ExportError, match="legacy: .*not factor of input size.*try exporter=dynamo"
        ):
            export_onnx(model, target, input_size=S, metadata=meta(), exporter="legacy")
        assert not target.exists()


def test_unet_at_deployment_size_320(tmp_path):
    model = small_model("unet")
    md = meta("unet", size=320)
    path = export_onnx(model, tmp_path / "u.onnx", input_size=320, metadata=md)
    assert check_parity(model, path, md.normalization.apply(heights(1, 320))) <= TOL
    h = OnnxHeuristic(path, threads=2, expected_crop_size=320)
    assert h.predict_logits(heights(1, 320)[0]).shape == (8, 320, 320)
    assert h.metadata.output == "logits of P(ACE fails), shape (1, 8, 320, 320)"


# --- the file format ----------------------------------------------------------------------
def test_unet_with_morph_features_exports_with_parity(tmp_path):
    """The fixed max / min filters export as ONNX MaxPool with torch's numbers, and add no
    H × W constant to the file (a full_like fill would be folded into one)."""
    from onnx import numpy_helper

    torch.manual_seed(0)
    model = build_model("unet", **SMALL_KWARGS["unet"], morph_kernels=[5, 11]).eval()
    path = export_onnx(model, tmp_path / "m.onnx", input_size=S, metadata=meta("unet"))
    assert check_parity(model, path, meta("unet").normalization.apply(heights(2))) <= TOL
    graph = onnx.load(str(path)).graph
    assert "MaxPool" in {n.op_type for n in graph.node}
    tensors = [numpy_helper.to_array(t) for t in graph.initializer] + [
        numpy_helper.to_array(a.t) for n in graph.node for a in n.attribute if a.name == "value"
    ]
    assert not [t.shape for t in tensors if t.shape[-2:] == (S, S)]


def test_unet_stem_and_head_export_as_strided_convolutions(tmp_path):
    """Space-to-depth and the stem's first conv export as one strided Conv, the head's 1 × 1
    conv and depth-to-space as one ConvTranspose: no SpaceToDepth or DepthToSpace copy in the
    graph, the first Conv reads the cells (and the morph features) directly."""
    torch.manual_seed(0)
    model = build_model("unet", **SMALL_KWARGS["unet"]).eval()
    path = export_onnx(model, tmp_path / "s.onnx", input_size=S, metadata=meta("unet"))
    assert check_parity(model, path, meta("unet").normalization.apply(heights(2))) <= TOL
    graph = onnx.load(str(path)).graph
    ops = [n.op_type for n in graph.node]
    assert "SpaceToDepth" not in ops and "DepthToSpace" not in ops
    first = next(n for n in graph.node if n.op_type == "Conv")
    attrs = {a.name: list(a.ints) for a in first.attribute}
    assert attrs["strides"] == [2, 2] and attrs["kernel_shape"] == [6, 6]
    # The head: one ConvTranspose (kernel and stride 2) beside the decoder's upsamplings.
    assert ops.count("ConvTranspose") == SMALL_KWARGS["unet"]["depth"] + 1


def test_metadata_props_keys_and_values(tiny):
    _, path = tiny
    p = props_of(path)
    assert p["mlnav.resolution"] == "0.05"
    assert p["mlnav.crop_size"] == "64"
    assert p["mlnav.model"] == "tiny"
    assert p["mlnav.heading_convention"] == HEADING_CONVENTION
    assert InputNormalization.from_json(p["mlnav.normalization"]) == InputNormalization(0.5, 3.0)
    assert p["mlnav.dataset_hash"] == "d41d8cd9" and p["mlnav.code_version"] == "abc123"
    assert p["mlnav.output"] == "logits of P(ACE fails), shape (1, 8, 64, 64)"
    assert p["mlnav.format_version"] == "1" and p["mlnav.exporter"] == "legacy"
    graph = onnx.load(str(path)).graph
    # fixed deployment shape, no symbolic axes
    dims = [
        [d.dim_value for d in v.type.tensor_type.shape.dim]
        for v in (graph.input[0], graph.output[0])
    ]
    assert dims == [[1, N_INPUT_CHANNELS, 64, 64], [1, 8, 64, 64]]
    assert [o.version for o in onnx.load(str(path)).opset_import if o.domain == ""] == [18]
    assert HeuristicMetadata.from_props(p) == meta()


def test_heading_convention_is_the_datasets():
    from mlnav.data.schema import HEADING_CONVENTION as DATASET_CONVENTION

    assert HEADING_CONVENTION == DATASET_CONVENTION


def test_dynamic_batch(tmp_path):
    torch.manual_seed(1)
    model = Tiny().eval()
    path = export_onnx(
        model, tmp_path / "b.onnx", input_size=S, metadata=meta(), dynamic_batch=True
    )
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert sess.get_inputs()[0].shape[0] == "batch"
    x = meta().normalization.apply(heights(3))
    with torch.no_grad():
        ref = model(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(sess.run(None, {"x": x})[0], ref, atol=TOL)
    assert props_of(path)["mlnav.output"] == "logits of P(ACE fails), shape (B, 8, 64, 64)"


def test_parity_detects_a_different_model(tiny):
    model, path = tiny
    other = Tiny().eval()
    other.load_state_dict(model.state_dict())
    with torch.no_grad():
        other.body[3].bias += 0.01  # every logit moves by exactly 0.01
    x = meta().normalization.apply(heights(1))
    assert check_parity(other, path, x) == pytest.approx(0.01, abs=1e-5)


def test_failed_export_leaves_the_old_file_alone(tmp_path, tiny):
    _, good = tiny
    target = tmp_path / "h.onnx"
    target.write_bytes(good.read_bytes())
    wrong = nn.Conv2d(N_INPUT_CHANNELS, 3, 1)  # 3 output channels, not 8
    with pytest.raises(ValueError, match=r"must output \(1, 8, 64, 64\)"):
        export_onnx(wrong, target, input_size=S, metadata=meta())
    assert target.read_bytes() == good.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.onnx"]  # no temp file left


def test_export_argument_errors(tmp_path):
    with pytest.raises(ValueError, match="input_size 32 differs from metadata.crop_size 64"):
        export_onnx(Tiny(), tmp_path / "h.onnx", input_size=32, metadata=meta())
    with pytest.raises(ValueError, match="unknown exporter 'jit'; valid: auto, dynamo, legacy"):
        export_onnx(Tiny(), tmp_path / "h.onnx", input_size=S, metadata=meta(), exporter="jit")
    with pytest.raises(ValueError, match="opset 13 < 17"):
        export_onnx(Tiny(), tmp_path / "h.onnx", input_size=S, metadata=meta(), opset=13)


# --- the loader ---------------------------------------------------------------------------
def test_loader_refuses_another_resolution(tiny):
    _, path = tiny
    with pytest.raises(HeuristicMismatchError, match=r"0\.05 m/cell.*0\.1 m/cell.*resample"):
        OnnxHeuristic(path, threads=1, expected_resolution=0.1)


def test_loader_refuses_another_crop_size(tiny):
    _, path = tiny
    with pytest.raises(HeuristicMismatchError, match=r"64×64-cell crops.*asks for 320×320"):
        OnnxHeuristic(path, threads=1, expected_crop_size=320)


def test_loader_refuses_another_heading_convention(tiny, tmp_path):
    _, path = tiny
    bad = rewrite_props(path, tmp_path / "h.onnx", heading_convention="channel k: k*45 deg CW")
    with pytest.raises(HeuristicMismatchError, match="heading convention"):
        OnnxHeuristic(bad, threads=1)


def test_loader_refuses_a_network_of_another_ace(tiny, tmp_path):
    # The file records the ACE whose labels it learned; the planner's ACE must be that one.
    _, path = tiny
    versioned = rewrite_props(path, tmp_path / "v3.onnx", ace_version="3")
    assert OnnxHeuristic(versioned, threads=1, expected_ace_version=3).metadata.ace_version == 3
    with pytest.raises(
        HeuristicMismatchError, match=r"ACE version 3.*version 4: the file is stale"
    ):
        OnnxHeuristic(versioned, threads=1, expected_ace_version=4)
    # A file from before ACE versions reads as 0 and is stale for any versioned planner.
    with pytest.raises(HeuristicMismatchError, match=r"an unversioned ACE.*abc123"):
        OnnxHeuristic(path, threads=1, expected_ace_version=1)
    assert OnnxHeuristic(path, threads=1).metadata.ace_version == 0  # no expectation: read


def test_missing_file_names_path_and_fix(tmp_path):
    missing = tmp_path / "none.onnx"
    with pytest.raises(FileNotFoundError, match=rf"{missing}.*python -m pipelines.export"):
        OnnxHeuristic(missing, threads=1)


def test_corrupt_file(tmp_path, tiny):
    _, path = tiny
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not an onnx model")
    truncated = tmp_path / "truncated.onnx"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    for bad in (junk, truncated):
        with pytest.raises(HeuristicLoadError, match="not a valid ONNX file"):
            OnnxHeuristic(bad, threads=1)
    assert issubclass(HeuristicLoadError, ValueError)  # mlnav.cli shows it as a user error


def test_missing_metadata_keys_are_listed(tiny, tmp_path):
    _, path = tiny
    bad = rewrite_props(path, tmp_path / "h.onnx", drop=("mlnav.resolution", "mlnav.normalization"))
    with pytest.raises(HeuristicLoadError, match="mlnav.resolution, mlnav.normalization"):
        OnnxHeuristic(bad, threads=1)
    newer = rewrite_props(path, tmp_path / "v9.onnx", format_version="9")
    with pytest.raises(HeuristicLoadError, match="metadata format 9"):
        OnnxHeuristic(newer, threads=1)


def test_threads_are_the_callers(tiny):
    _, path = tiny
    opts = OnnxHeuristic(path, threads=2).session_options
    assert opts.intra_op_num_threads == 2
    assert opts.inter_op_num_threads == 1
    assert opts.execution_mode == ort.ExecutionMode.ORT_SEQUENTIAL
    assert opts.graph_optimization_level == ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    assert OnnxHeuristic(path, threads=1).session_options.intra_op_num_threads == 1
    with pytest.raises(TypeError):
        OnnxHeuristic(path)  # no default: the planner decides
    with pytest.raises(ValueError, match="threads must be a positive int"):
        OnnxHeuristic(path, threads=0)


def test_predict_refuses_a_wrong_shape(tiny):
    _, path = tiny
    h = OnnxHeuristic(path, threads=1)
    with pytest.raises(ValueError, match=r"one \(64, 64\) height crop.*got shape \(1, 64, 64\)"):
        h.predict_logits(np.zeros((1, S, S), np.float32))


def test_planner_module_imports_no_torch():
    code = (
        "import sys; import mlnav.planner.heuristic_onnx; "
        "bad = {'torch', 'onnx', 'h5py'} & set(sys.modules); assert not bad, bad"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


# --- checkpoint → ONNX → planner ----------------------------------------------------------
def write_checkpoint(path: Path, model: nn.Module, **hp_changes) -> Path:
    """A checkpoint as HeuristicModule saves it: weights under ``model.``, hyper-parameters."""
    state = {f"model.{k}": v for k, v in model.state_dict().items()}
    state["val_metrics.auroc.confmat"] = torch.zeros(3)  # non-network state: ignored
    hp = {
        "model_name": "unet",
        "model_kwargs": SMALL_KWARGS["unet"],
        "lr": 1e-3,
        "normalization": InputNormalization(height_scale=0.5, clip=3.0).to_json(),
        "resolution": 0.1,
        "crop_size": S,
        "dataset_hash": "feedbeef",
    }
    hp.update(hp_changes)
    hp = {k: v for k, v in hp.items() if v is not None}
    torch.save({"state_dict": state, "hyper_parameters": hp, "epoch": 3}, path)
    return path


def test_checkpoint_to_onnx_to_planner(tmp_path):
    model = small_model("unet", seed=3)
    ckpt = write_checkpoint(tmp_path / "best.ckpt", model)
    loaded, md = load_model_from_checkpoint(ckpt)
    assert not loaded.training
    for (k, a), b in zip(model.state_dict().items(), loaded.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    assert (md.model, md.resolution, md.crop_size, md.dataset_hash) == ("unet", 0.1, S, "feedbeef")
    assert md.ace_version == 0  # the checkpoint's hyper-parameters name no ACE version
    versioned = write_checkpoint(tmp_path / "v.ckpt", model, ace_version=5)
    assert load_model_from_checkpoint(versioned)[1].ace_version == 5
    versioned.unlink()
    assert md.normalization == InputNormalization(0.5, 3.0)
    assert md.heading_convention == HEADING_CONVENTION

    # dataset parity: a validation shard as mlnav.data writes it (height + resolution/crop attrs)
    (tmp_path / "ds" / "val").mkdir(parents=True)
    with h5py.File(tmp_path / "ds" / "val" / "shard-00000.h5", "w") as f:
        f["height"] = heights(3, seed=5)
        f["ceiling"] = heights(3, seed=6) + 0.3  # read where height is unknown
        f.attrs["resolution"], f.attrs["crop_size"] = 0.1, S
    out = tmp_path / "models" / "heuristic.onnx"
    report = export_checkpoint(ckpt, out, dataset_dir=tmp_path / "ds", n_random=2)
    assert report.path == out and out.is_file()
    assert report.parity_random <= TOL and report.parity_dataset <= TOL and report.n_dataset == 3
    assert report.exporter == "dynamo" and report.size_mb == pytest.approx(out.stat().st_size / 1e6)

    h = OnnxHeuristic(out, threads=1, expected_resolution=0.1, expected_crop_size=S)
    crop = heights(1, seed=9)[0]
    np.testing.assert_allclose(
        h.predict_logits(crop), torch_logits(model, md.normalization, crop), atol=TOL
    )

    assert h.metadata.pos_weight == 1.0  # trained without class weights: read as is

    # A fail-class weight w = 4 in the BCE multiplies the learned odds by 4: the planner-side
    # probability divides it out, sigmoid(logit - ln 4); e.g. logit 0 -> 1 / (1 + 4) = 0.2.
    weighted = write_checkpoint(tmp_path / "w.ckpt", model, pos_weight=4.0)
    export_checkpoint(weighted, tmp_path / "w.onnx", n_random=1)
    hw = OnnxHeuristic(tmp_path / "w.onnx", threads=1)
    assert hw.metadata.pos_weight == 4.0
    z = hw.predict_logits(crop).astype(np.float64)
    np.testing.assert_allclose(hw.predict_proba(crop), 1 / (1 + 4.0 * np.exp(-z)), atol=1e-6)
    (tmp_path / "w.ckpt").unlink()
    (tmp_path / "w.onnx").unlink()

    with pytest.raises(ParityError, match="not written"):
        export_checkpoint(ckpt, tmp_path / "strict.onnx", n_random=1, tol=-1.0, exporter="legacy")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best.ckpt", "ds", "models"]


def test_bad_checkpoints(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint at .*pipelines.train"):
        load_model_from_checkpoint(tmp_path / "none.ckpt")
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"\x00garbage")
    with pytest.raises(ValueError, match="cannot read checkpoint"):
        load_model_from_checkpoint(junk)
    torch.save({"weights": {}}, tmp_path / "plain.ckpt")
    with pytest.raises(ValueError, match="not a Lightning checkpoint"):
        load_model_from_checkpoint(tmp_path / "plain.ckpt")

    model = small_model("unet")
    ckpt = write_checkpoint(tmp_path / "a.ckpt", model, resolution=None, dataset_hash=None)
    with pytest.raises(ValueError, match="lacks hyper-parameter.*resolution, dataset_hash"):
        load_model_from_checkpoint(ckpt)
    ckpt = write_checkpoint(
        tmp_path / "b.ckpt", model, model_kwargs={"base_channels": 8, "depth": 2}
    )
    with pytest.raises(ValueError, match="do not fit unet.*model_kwargs"):
        load_model_from_checkpoint(ckpt)
    ckpt = write_checkpoint(tmp_path / "c.ckpt", model, normalization="{not json")
    with pytest.raises(ValueError, match="unusable hyper-parameters"):
        load_model_from_checkpoint(ckpt)
    torch.save({"state_dict": {"net.w": torch.zeros(1)}, "hyper_parameters": {
        "model_name": "unet", "model_kwargs": {}, "normalization": "{}", "resolution": 0.05,
        "crop_size": 64, "dataset_hash": ""}}, tmp_path / "d.ckpt")  # fmt: skip
    with pytest.raises(ValueError, match="no weights under the prefix 'model.'"):
        load_model_from_checkpoint(tmp_path / "d.ckpt")


def test_cli(tmp_path):
    from hydra import compose, initialize_config_dir

    from pipelines.export import _export, _summary

    ckpt = write_checkpoint(tmp_path / "best.ckpt", small_model("unet"))
    out = tmp_path / "h.onnx"
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("export", overrides=[f"checkpoint={ckpt}", f"out={out}", "n_random=1"])
    text = _summary(_export(cfg), cfg.parity_tol)
    assert out.is_file() and str(out) in text and "MB" in text and "parity max |Δ logit|" in text

    # a user error: its message alone, exit status 2
    bad = subprocess.run(
        [sys.executable, "-m", "pipelines.export", f"checkpoint={tmp_path / 'none.ckpt'}",
         f"hydra.run.dir={tmp_path / 'hydra'}"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert bad.returncode == 2
    assert "error: no checkpoint at" in bad.stderr and "Traceback" not in bad.stderr


def test_random_parity_crops_are_terrain_like():
    """The export's random crops: seeded, ~10 % unknown, heights a rover could meet (a plane of
    at most 14° across the 16 m crop, bumps and rocks below half a metre), not white noise."""
    a = random_heights(np.random.default_rng(3), 2, 320, 0.05)
    b = random_heights(np.random.default_rng(3), 2, 320, 0.05)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (2, 320, 320) and a.dtype == np.float32
    assert 0.08 < np.isnan(a).mean() < 0.12
    known = a[0][np.isfinite(a[0])]
    assert np.abs(known).max() < 0.25 * 8 * np.sqrt(2) + 1.0
    # neighbouring cells differ by slope steps and rock edges, not by decimetres everywhere
    step = np.abs(np.diff(a[0], axis=1))
    assert np.nanmedian(step) < 0.02


def test_latency_benchmark_times_an_exported_file(tiny, tmp_path, monkeypatch, capsys):
    """``bench_heuristic.py --onnx FILE``: the file through the planner's loader at its own
    crop size, no architecture built beside it unless --models names one; a missing file is
    a usage error naming the fix."""
    import json
    import sys

    from benchmarks import bench_heuristic

    _, path = tiny
    out = tmp_path / "b.json"
    argv = ["bench_heuristic.py", "--onnx", str(path), "--runs", "20", "--json", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    bench_heuristic.main()
    figures = json.loads(out.read_text())
    assert figures["tiny_crop_size"] == S and figures["tiny_ort1_ms"] > 0
    assert figures["tiny_onnx_mb"] == pytest.approx(path.stat().st_size / 1e6)
    assert not [k for k in figures if k.startswith(("tiny_torch", "tiny_parity", "unet_"))]
    assert "deployment target met" in capsys.readouterr().out
    monkeypatch.setattr(sys, "argv", ["bench_heuristic.py", "--onnx", str(tmp_path / "no")])
    with pytest.raises(SystemExit):
        bench_heuristic.main()
    assert "no such file; export one with pipelines.export" in capsys.readouterr().err


def test_latency_benchmark_names_files_apart():
    """Two ``--onnx`` files with one stem (a trained and a shipped heuristic.onnx), or a stem
    that is a benchmarked model's name, get their paths as names, so no figure overwrites
    another in the JSON."""
    from pathlib import Path

    from benchmarks.bench_heuristic import onnx_labels

    a, b, c = Path("models/heuristic.onnx"), Path("pretrained/heuristic.onnx"), Path("x/r.onnx")
    assert onnx_labels([a, b, c], []) == [("models/heuristic", a), ("pretrained/heuristic", b),
                                          ("r", c)]  # fmt: skip
    assert onnx_labels([Path("d/unet.onnx")], ["unet"]) == [("d/unet", Path("d/unet.onnx"))]
