"""ONNX export of a trained heuristic network, with the metadata the planner checks.

    checkpoint (Lightning) ──load_model_from_checkpoint──▶ nn.Module + HeuristicMetadata
        ──export_onnx──▶ heuristic.onnx (fixed (1, 3, S, S) input, metadata_props)
        ──check_parity──▶ max |torch − onnxruntime| of the logits

The file's contract (input normalization, metadata, calibration) is
:mod:`mlnav.heuristic_contract`; the planner reads the file through it
(:class:`mlnav.planner.heuristic_onnx.OnnxHeuristic`, numpy + onnxruntime only), and this module
checks the file with it before publishing. Input (1, 3, S, S) float32 =
``InputNormalization.apply`` of an (S, S) relative-height crop and its ceilings; output
(1, 8, S, S) float32 logits of P(ACE fails), channel k at heading k·45° CCW from east.

Checkpoint contract (what :class:`mlnav.models.lightning_module.HeuristicModule` saves): a
``torch.save``'d dict with ``state_dict`` (the network's weights under the prefix ``model.``;
other keys, e.g. metric states, are ignored) and ``hyper_parameters`` holding at least
``model_name`` (str), ``model_kwargs`` (dict), ``normalization`` (InputNormalization JSON),
``resolution`` (m/cell), ``crop_size`` (cells), ``dataset_hash`` (str); optional
``code_version`` and ``heading_convention`` (else: this checkout's / the dataset schema's),
and ``refiner`` (a refined U-Net's :class:`~mlnav.models.components.pose_refiner.PoseRefiner`
arguments, written by ``pipelines.refine``).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import pickle
import uuid
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn as nn

from mlnav.heuristic_contract import (
    N_INPUT_CHANNELS,
    N_OUTPUT_CHANNELS,
    PROP_PREFIX,
    HeuristicMetadata,
    InputNormalization,
    load_heuristic_file,
    open_session,
    output_description,
)

log = logging.getLogger(__name__)

EXPORTERS = ("auto", "dynamo", "legacy")
INPUT_NAME = "x"  # (1, 3, S, S) normalized height or ceiling, known and occluded masks
OUTPUT_NAME = "logits"  # (1, 8, S, S)
PARITY_TOL = 1e-4  # max |logit difference| accepted between torch and onnxruntime
# A refined U-Net's poses within this of its band's edge are not compared (ORT's logits differ
# from torch's by ~3e-5, and such a pose may be decided on either side).
PARITY_EDGE_EPS = 1e-3
REQUIRED_HPARAMS = ("model_name", "model_kwargs", "normalization", "resolution", "crop_size",
                    "dataset_hash")  # fmt: skip

# exporter="auto": the torch.export-based (dynamo) exporter first, the TorchScript (legacy) one
# as fallback with the reason logged. Dynamo exports all four architectures within the parity
# tolerance; legacy fails pspnet (adaptive pooling to 3 and 6 bins of a 40×40 map: "output size
# that are not factor of input size"), and would fail segnet had it used nn.MaxUnpool2d (its
# size check raises under tracing; mlnav's SegNet unpools with a scatter for that reason). Where
# both work, dynamo's graph runs as fast or faster and is as small or smaller (legacy
# constant-folds the unpooling's zero buffers into weights). Dynamo is also the exporter torch
# maintains (legacy is deprecated).
AUTO_ORDER = ("dynamo", "legacy")


class ExportError(ValueError):
    """No exporter tried could turn the model into ONNX."""


class ParityError(ValueError):
    """ONNX Runtime's logits differ from torch's by more than the tolerance."""


# --- export ---------------------------------------------------------------------------------
def export_onnx(
    model: nn.Module,
    path: str | Path,
    *,
    input_size: int,
    metadata: HeuristicMetadata,
    opset: int = 18,
    exporter: str = "auto",
    dynamic_batch: bool = False,
) -> Path:
    """Export ``model`` ((B, 3, S, S) → (B, 8, S, S) logits) to ONNX at ``path``.

    The graph takes the deployment input (1, 3, S, S) with S = ``input_size`` (cells), fixed so
    that ONNX Runtime can plan every buffer once; ``dynamic_batch`` makes the batch axis
    symbolic (B, 3, S, S) for offline batch scoring. ``metadata`` goes into the file's
    ``metadata_props`` (``mlnav.*`` keys, plus ``mlnav.exporter``); its ``crop_size`` must be
    ``input_size``. ``exporter``: "dynamo" (torch.export), "legacy" (TorchScript) or "auto"
    (see ``AUTO_ORDER``). ``opset`` ≥ 17; 18 by default because it is the dynamo exporter's
    own opset: asking for 17 adds a down-conversion that silently keeps 18 for deeplabv3plus
    and pspnet (logged). The file is written whole or not at all (temp file + rename).
    Returns the path.
    """
    import onnx

    path = Path(path)
    _check_export_args(exporter, opset, input_size, metadata)
    with _eval_mode(model):
        example = _example_input(model, input_size, batch=2 if dynamic_batch else 1)
        _check_model_shapes(model, example)
        proto, name = _run_exporters(model, example, opset, exporter, dynamic_batch)
    used_opset = next((o.version for o in proto.opset_import if o.domain in ("", "ai.onnx")), None)
    if used_opset != opset:
        log.warning("asked for opset %d, the %s exporter wrote opset %s", opset, name, used_opset)
    _set_metadata(proto, metadata, name, input_size, dynamic_batch)
    onnx.checker.check_model(proto, full_check=True)
    _save_atomic(proto, path)
    log.debug("exported %s with %s (opset %s) to %s", metadata.model, name, used_opset, path)
    return path


def _check_export_args(
    exporter: str, opset: int, input_size: int, metadata: HeuristicMetadata
) -> None:
    if exporter not in EXPORTERS:
        raise ValueError(f"unknown exporter {exporter!r}; valid: {', '.join(EXPORTERS)}")
    if opset < 17:
        raise ValueError(f"opset {opset} < 17: the planner's ONNX Runtime files need opset ≥ 17")
    if metadata.crop_size != input_size:
        raise ValueError(
            f"input_size {input_size} differs from metadata.crop_size {metadata.crop_size}: the "
            "planner feeds crops of the metadata's size; export at the deployment crop size"
        )


def _run_exporters(
    model: nn.Module, example: torch.Tensor, opset: int, exporter: str, dynamic_batch: bool
) -> tuple[Any, str]:
    """(ONNX ModelProto, the exporter's name) of the first exporter of ``exporter`` that
    works; ExportError naming each one's reason if none does."""
    order = AUTO_ORDER if exporter == "auto" else (exporter,)
    errors: list[str] = []
    for name in order:
        try:
            return _EXPORT_FNS[name](model, example, opset, dynamic_batch), name
        except Exception as e:  # each exporter raises its own zoo of types
            reason = f"{name}: {type(e).__name__}: {_first_line(e)}"
            errors.append(reason)
            if name != order[-1]:
                log.warning("ONNX export with %s failed, trying %s", reason, order[-1])
    hint = f"; try exporter={'dynamo' if exporter == 'legacy' else 'legacy'}"
    raise ExportError(
        f"ONNX export of {type(model).__name__} failed with every exporter tried: "
        + "; ".join(errors)
        + (hint if exporter != "auto" else "")
    )


def _set_metadata(
    proto: Any, metadata: HeuristicMetadata, exporter: str, input_size: int, dynamic_batch: bool
) -> None:
    """The file's ``metadata_props`` (``mlnav.*`` keys and ``mlnav.exporter``) and doc string."""
    props = metadata.to_props()
    if dynamic_batch:
        props[PROP_PREFIX + "output"] = output_description(metadata.crop_size, batch="B")
    props[PROP_PREFIX + "exporter"] = exporter
    del proto.metadata_props[:]
    for k, v in props.items():
        proto.metadata_props.add(key=k, value=v)
    proto.doc_string = (
        f"MLNav learned ACE heuristic ({metadata.model}): input {INPUT_NAME} "
        f"({'B' if dynamic_batch else 1}, {N_INPUT_CHANNELS}, S, S), S = {input_size} cells at "
        f"{metadata.resolution} m/cell; output {props[PROP_PREFIX + 'output']}"
    )


def _save_atomic(proto: Any, path: Path) -> None:
    """``proto`` as one self-contained file at ``path``, written whole or not at all."""
    import onnx

    path.parent.mkdir(parents=True, exist_ok=True)
    # Same folder (os.replace is atomic only within one file system); not mkstemp, whose 0600
    # mode would stick to the published file.
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")
    try:
        # One self-contained file: the planner ships a single artifact, the weights are MBs.
        onnx.save_model(proto, tmp, save_as_external_data=False)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _export_dynamo(model: nn.Module, example: torch.Tensor, opset: int, dynamic_batch: bool):
    dynamic_shapes = ({0: torch.export.Dim("batch", min=1, max=1024)},) if dynamic_batch else None
    with warnings.catch_warnings(), _quiet_torch_onnx_logs():
        # The opset < 18 note ("will be converted with the onnx C API") is expected: logged below.
        warnings.simplefilter("ignore")
        program = torch.onnx.export(
            model,
            (example,),
            None,
            dynamo=True,
            opset_version=opset,
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            dynamic_shapes=dynamic_shapes,
            optimize=True,
            verbose=False,
        )
    return program.model_proto


def _export_legacy(model: nn.Module, example: torch.Tensor, opset: int, dynamic_batch: bool):
    import onnx

    axes = {INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}} if dynamic_batch else None
    buf = io.BytesIO()
    with warnings.catch_warnings():
        # Chosen on purpose (see AUTO_ORDER); its deprecation notice is not news to the user.
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            model,
            (example,),
            buf,
            dynamo=False,
            opset_version=opset,
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            dynamic_axes=axes,
            do_constant_folding=True,
        )
    return onnx.load_from_string(buf.getvalue())


_EXPORT_FNS = {"dynamo": _export_dynamo, "legacy": _export_legacy}


@contextlib.contextmanager
def _quiet_torch_onnx_logs() -> Iterator[None]:
    """Silence torch.onnx's INFO/WARNING chatter (opset conversion notes) for one export."""
    loggers = [
        logging.getLogger(n) for n in ("torch.onnx", "torch.export", "onnxscript", "onnx_ir")
    ]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


@contextlib.contextmanager
def _eval_mode(model: nn.Module) -> Iterator[None]:
    """Eval mode (BatchNorm running stats, no dropout) for the block; the old mode after."""
    was_training = model.training
    model.eval()
    try:
        yield
    finally:
        model.train(was_training)


def _device(model: nn.Module) -> torch.device:
    p = next(iter(model.parameters()), None)
    return p.device if p is not None else torch.device("cpu")


def _example_input(model: nn.Module, size: int, batch: int) -> torch.Tensor:
    # Values do not shape the graph (no data-dependent control flow); a fixed seed keeps
    # exports reproducible. Channels 1 and 2 are 0/1 known and occluded masks, as the planner
    # feeds them.
    g = torch.Generator().manual_seed(0)
    x = torch.randn(batch, N_INPUT_CHANNELS, size, size, generator=g)
    x[:, 1] = (x[:, 1] > -1.0).float()
    x[:, 2] = (1.0 - x[:, 1]) * (x[:, 2] > 0).float()
    return x.to(_device(model))


def _check_model_shapes(model: nn.Module, example: torch.Tensor) -> None:
    with torch.no_grad():
        out = model(example)
    b, _, s, _ = example.shape
    if tuple(out.shape) != (b, N_OUTPUT_CHANNELS, s, s):
        raise ValueError(
            f"{type(model).__name__} maps {tuple(example.shape)} to {tuple(out.shape)}; the "
            f"heuristic must output ({b}, {N_OUTPUT_CHANNELS}, {s}, {s}) logits"
        )


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return (text.splitlines()[0] if text else "")[:300]


# --- parity ---------------------------------------------------------------------------------
def random_heights(rng: np.random.Generator, n: int, size: int, resolution: float) -> np.ndarray:
    """``n`` random terrain-like relative-height crops (m), (n, size, size): a tilted plane
    (up to 14°) and fractal relief of 0.1 m rms (the terrain generator's own
    ``mlnav.terrain.fractal``), rocks up to 0.5 m and ~10 % unknown cells.

    Inputs the planner can produce, not the dataset's: white noise of ±0.5 m per cell would
    drive a trained net's logits to hundreds, where float32 rounding alone differs between
    torch and ONNX Runtime by more than the parity tolerance, so an absolute 1e-4 parity test
    would judge rounding, not the export.
    """
    from mlnav.terrain.fractal import fractal_relief, planar_slope

    out = np.empty((n, size, size), np.float32)
    for i in range(n):
        plane = planar_slope(
            (size, size), resolution, rng.uniform(0.0, 14.0), rng.uniform(0.0, 360.0)
        )
        bumps = fractal_relief((size, size), resolution, 0.1, 0.8, rng)
        spikes = rng.random((size, size)) < 0.002
        rocks = np.where(spikes, rng.uniform(0.05, 0.5, (size, size)), 0.0).astype(np.float32)
        rocks = cv2.dilate(rocks, np.ones((7, 7), np.uint8))
        out[i] = plane + bumps + rocks
    out[rng.random(out.shape) < 0.1] = np.nan
    return out


def check_parity(
    model: nn.Module, onnx_path: str | Path, inputs: np.ndarray, threads: int = 1
) -> float:
    """Max |logit| difference between torch (eval, no_grad) and ONNX Runtime over ``inputs``.

    ``inputs``: (N, 3, S, S) or (3, S, S) float32 network inputs (already normalized). Runs
    the file one sample at a time through the same session setup as the planner's
    (:func:`~mlnav.heuristic_contract.open_session`, ``threads`` intra-op threads). A NaN/inf
    anywhere in either output returns inf, so the check cannot pass by accident. A model with a
    ``parity_exclusions(x, eps)`` method (a refined U-Net) names poses whose output may jump
    between two valid values under float differences; they are skipped
    (``PARITY_EDGE_EPS`` of the torch logit deciding them).
    """
    x = np.asarray(inputs, dtype=np.float32)
    if x.ndim == 3:
        x = x[None]
    if x.ndim != 4 or x.shape[1] != N_INPUT_CHANNELS:
        raise ValueError(f"inputs must be (N, {N_INPUT_CHANNELS}, S, S), got shape {x.shape}")
    session = open_session(onnx_path, threads)
    name_in, name_out = session.get_inputs()[0].name, session.get_outputs()[0].name
    worst = 0.0
    with _eval_mode(model), torch.no_grad():
        for sample in x:
            xt = torch.from_numpy(sample[None]).to(_device(model))
            ref = model(xt).float().cpu().numpy()
            (got,) = session.run([name_out], {name_in: sample[None]})
            if got.shape != ref.shape:
                raise ValueError(f"ONNX output shape {got.shape} differs from torch's {ref.shape}")
            diff = np.abs(got.astype(np.float64) - ref.astype(np.float64))
            if not np.all(np.isfinite(diff)):
                return float("inf")
            exclusions = getattr(model, "parity_exclusions", None)
            skip = None if exclusions is None else exclusions(xt, PARITY_EDGE_EPS)
            if skip is not None:
                diff[skip.cpu().numpy()] = 0.0
            worst = max(worst, float(diff.max()))
    return worst


# --- checkpoint -----------------------------------------------------------------------------
def load_model_from_checkpoint(path: str | Path) -> tuple[nn.Module, HeuristicMetadata]:
    """Rebuild the trained network (eval mode, CPU) and its metadata from a Lightning checkpoint.

    See the module docstring for the checkpoint contract. Raises FileNotFoundError for a
    missing file and ValueError naming the problem for an unreadable file, missing
    hyper-parameters or weights that do not fit the architecture.
    """
    from mlnav.models.factory import build_network
    from mlnav.runs import code_version

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"no checkpoint at {path}; train one with `python -m pipelines.train` (writes "
            "<out_dir>/best.ckpt; a refined U-Net's comes from `python -m pipelines.refine`) "
            "and pass checkpoint=<that file>"
        )
    ckpt = _torch_load(path)
    if not isinstance(ckpt, Mapping) or "state_dict" not in ckpt:
        keys = sorted(ckpt)[:8] if isinstance(ckpt, Mapping) else type(ckpt).__name__
        raise ValueError(
            f"{path} is not a Lightning checkpoint (no 'state_dict'; found {keys}); pass a "
            ".ckpt written by `python -m pipelines.train`"
        )
    hp = dict(ckpt.get("hyper_parameters") or {})
    missing = [k for k in REQUIRED_HPARAMS if k not in hp]
    if missing:
        raise ValueError(
            f"checkpoint {path} lacks hyper-parameter(s) {', '.join(missing)} (has: "
            f"{', '.join(sorted(hp)) or 'none'}); it was not written by "
            "mlnav.models.lightning_module.HeuristicModule, which saves them all: retrain"
        )
    prefix = "model."
    state = {k[len(prefix) :]: v for k, v in ckpt["state_dict"].items() if k.startswith(prefix)}
    if not state:
        raise ValueError(
            f"checkpoint {path} has no weights under the prefix {prefix!r} (keys like "
            f"{sorted(ckpt['state_dict'])[:3]}); the LightningModule must hold its network as "
            "self.model"
        )
    try:
        metadata = HeuristicMetadata(
            resolution=float(hp["resolution"]),
            crop_size=int(hp["crop_size"]),
            model=str(hp["model_name"]),
            normalization=_normalization(hp["normalization"]),
            dataset_hash=str(hp["dataset_hash"]),
            code_version=str(hp.get("code_version") or code_version()),
            heading_convention=str(hp.get("heading_convention") or _dataset_heading_convention()),
            # class-weighted BCE shifts the logits by ln(pos_weight) (heuristic_contract)
            pos_weight=float(hp.get("pos_weight") or 1.0),
            # the labels' ACE (the dataset's); 0 for a checkpoint from before ACE versions
            ace_version=int(hp.get("ace_version") or 0),
        )
    except (TypeError, ValueError) as e:
        raise ValueError(f"checkpoint {path} has unusable hyper-parameters: {e}") from e
    kwargs = dict(hp["model_kwargs"] or {})
    model = build_network(metadata.model, kwargs, hp.get("refiner"))
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise ValueError(
            f"checkpoint {path}: its weights do not fit {metadata.model}({kwargs}): "
            f"{_first_line(e)}; the checkpoint's model_name/model_kwargs must be the ones it "
            "was trained with"
        ) from e
    return model.eval(), metadata


def _torch_load(path: Path) -> Any:
    import zipfile

    def unreadable(e: BaseException | None = None) -> ValueError:
        why = (
            "not a torch.save zip archive" if e is None else f"{type(e).__name__}: {_first_line(e)}"
        )
        return ValueError(
            f"cannot read checkpoint {path} ({why}): truncated, or not a checkpoint; pass a .ckpt "
            "written by `python -m pipelines.train`"
        )

    if not zipfile.is_zipfile(path):  # torch.save's format since 1.6; Lightning writes it
        raise unreadable()
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        unsupported = [ln.strip() for ln in str(e).splitlines() if "Unsupported global" in ln]
        if not unsupported:
            raise unreadable(e) from e
        # weights_only refuses Python objects beyond plain containers (e.g. an OmegaConf
        # DictConfig among the hyper-parameters); these files come from our own training.
        log.warning("%s holds Python objects (%s); loading it with full unpickling", path,
                    unsupported[0][:200])  # fmt: skip
    except Exception as e:
        raise unreadable(e) from e
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:
        raise unreadable(e) from e


def _normalization(value: Any) -> InputNormalization:
    if isinstance(value, InputNormalization):
        return value
    if isinstance(value, Mapping):
        return InputNormalization(**value)
    return InputNormalization.from_json(str(value))


def _dataset_heading_convention() -> str:
    from mlnav.grid import HEADING_CONVENTION

    return HEADING_CONVENTION


# --- the pipeline stage -------------------------------------------------------------------
@dataclass(frozen=True)
class ExportReport:
    """What ``python -m pipelines.export`` did: file, size (MB), parity (max |Δ logit|)."""

    path: Path
    metadata: HeuristicMetadata
    exporter: str
    size_mb: float
    parity_random: float
    parity_dataset: float | None
    n_random: int
    n_dataset: int


def export_checkpoint(
    checkpoint: str | Path,
    out: str | Path,
    *,
    exporter: str = "auto",
    opset: int = 18,
    dataset_dir: str | Path | None = None,
    n_random: int = 4,
    n_dataset: int = 8,
    tol: float = PARITY_TOL,
    threads: int = 1,
    seed: int = 0,
) -> ExportReport:
    """Checkpoint → ONNX at ``out``, parity-checked on ``n_random`` random crops (and the first
    ``n_dataset`` crops of ``<dataset_dir>/val``); ``out`` is written only if the worst
    parity ≤ ``tol``, else ParityError. Checks the result with
    :func:`~mlnav.heuristic_contract.load_heuristic_file`, as the planner will, before putting
    it in place."""
    model, metadata = load_model_from_checkpoint(checkpoint)
    out = Path(out)
    s = metadata.crop_size
    rng = np.random.default_rng(seed)
    random_inputs = metadata.normalization.apply(
        random_heights(rng, n_random, s, metadata.resolution)
    )
    dataset_inputs = None
    if dataset_dir is not None:
        dataset_inputs = metadata.normalization.apply(
            *_val_heights(Path(dataset_dir), metadata, n_dataset)
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    staged = out.with_name(f".{out.name}.staged")
    try:
        export_onnx(model, staged, input_size=s, metadata=metadata, opset=opset, exporter=exporter)
        parity_random = check_parity(model, staged, random_inputs, threads)
        parity_dataset = (
            None if dataset_inputs is None else check_parity(model, staged, dataset_inputs, threads)
        )
        worst = max(parity_random, parity_dataset or 0.0)
        if not worst <= tol:
            raise ParityError(
                f"ONNX logits differ from torch's by {worst:.3g} > {tol:g} "
                f"(random {parity_random:.3g}"
                + ("" if parity_dataset is None else f", dataset {parity_dataset:.3g}")
                + f"); {out} not written. Try the other exporter (exporter=dynamo|legacy) or "
                "another opset (opset=17..20)"
            )
        heuristic = load_heuristic_file(
            staged, threads=threads, expected_resolution=metadata.resolution, expected_crop_size=s
        )
        used = _exporter_of(staged)
        os.replace(staged, out)
    finally:
        if staged.exists():
            staged.unlink()
    return ExportReport(
        path=out,
        metadata=heuristic.metadata,
        exporter=used,
        size_mb=out.stat().st_size / 1e6,
        parity_random=parity_random,
        parity_dataset=parity_dataset,
        n_random=len(random_inputs),
        n_dataset=0 if dataset_inputs is None else len(dataset_inputs),
    )


def _exporter_of(path: Path) -> str:
    import onnx

    proto = onnx.load(str(path), load_external_data=False)
    return next((p.value for p in proto.metadata_props if p.key == PROP_PREFIX + "exporter"), "?")


def _val_heights(root: Path, metadata: HeuristicMetadata, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, S, S) ``height`` and ``ceiling`` crops from the first validation shard under
    ``root``."""
    import h5py

    shards = sorted((root / "val").glob("shard-*.h5"))
    if not shards:
        raise FileNotFoundError(
            f"no validation shards {root / 'val' / 'shard-*.h5'}; give the dataset directory "
            "written by `python -m pipelines.make_dataset` (dataset_dir=...) or leave it unset"
        )
    with h5py.File(shards[0], "r") as f:
        if "height" not in f or "ceiling" not in f:
            raise ValueError(
                f"{shards[0]} has no 'height' or 'ceiling' dataset; is it an mlnav dataset shard?"
            )
        res, crop = f.attrs.get("resolution"), f.attrs.get("crop_size")
        if crop is not None and int(crop) != metadata.crop_size:
            raise ValueError(
                f"{shards[0]} holds {int(crop)}-cell crops, the checkpoint's model takes "
                f"{metadata.crop_size}; use the dataset it was trained on"
            )
        if res is not None and not np.isclose(float(res), metadata.resolution):
            raise ValueError(
                f"{shards[0]} is at {float(res)} m/cell, the checkpoint at "
                f"{metadata.resolution} m/cell; use the dataset it was trained on"
            )
        return (
            np.asarray(f["height"][:n], dtype=np.float32),
            np.asarray(f["ceiling"][:n], dtype=np.float32),
        )
