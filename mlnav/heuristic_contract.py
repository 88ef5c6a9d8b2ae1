"""The learned heuristic's contract: what training, export and the planner agree on, in one
place. numpy and the standard library only (ONNX Runtime is imported where a session opens),
so the planner reads heuristic files without torch and training writes what it reads.

- The input (:class:`InputNormalization`): 3 channels, (3, H, W) float32, for a rover-centric
  crop
  - channel 0: height relative to the ground under the rover, divided by ``height_scale`` (m)
    and clipped to ±``clip``; on an occluded cell its ceiling (the camera's sight line passed
    over it: the terrain there is no higher), the same way; other unknown cells 0;
  - channel 1: known mask (1 measured, 0 unknown);
  - channel 2: occluded mask (1 where channel 0 holds a ceiling).
  ACE counts an occluded cell at its ceiling in its upper bounds (its lower bounds use known
  cells only), so the labels depend on it (``benchmarks/bench_label_information.py``
  measures how much). The three channels carry every height ACE reads; its noise margin
  (± kσ of the map's ``variance`` layer) is not an input. Relative heights are already
  invariant to the terrain's absolute elevation; one fixed scale (not per-sample
  standardization) keeps slopes comparable between samples, which ACE's pitch and roll
  limits depend on.
- The output: (8, H, W) logits of P(ACE fails), channel k at heading k·45° CCW from east.
- The calibration: class-weighted BCE with fail-class weight w learns the odds of failing
  times w, so calibrated P(fail) = sigmoid(logit − ln w) and a pose fails when its logit
  exceeds :func:`decision_logit` = ln w (training's metrics, the refiner's band and the
  planner all take it from here).
- The file: an ONNX graph whose ``metadata_props`` hold :class:`HeuristicMetadata` (map
  resolution, crop size, heading convention, normalization, w, provenance), opened with
  :func:`open_session` (explicit threads) and checked by :func:`load_heuristic_file`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mlnav.grid import HEADING_CONVENTION

# --- input and output -------------------------------------------------------------------
N_INPUT_CHANNELS = 3  # height-or-ceiling, known, occluded
N_OUTPUT_CHANNELS = 8  # one per heading channel k (k·45° CCW from east): logit of P(ACE fails)


@dataclass(frozen=True)
class InputNormalization:
    """The input transform of the networks (see the module docstring), stored with every
    checkpoint and ONNX file so that the planner applies exactly what training applied."""

    height_scale: float = 1.0  # m per unit
    clip: float = 4.0  # units; ±4 m covers a 16 m crop on a 25° slope

    def apply(self, height: np.ndarray, ceiling: np.ndarray | None = None) -> np.ndarray:
        """(..., H, W) relative heights (NaN = unknown) and, optionally, relative ceilings of
        the same shape (NaN = none; the map's ``ceiling`` layer minus the same reference) →
        (..., 3, H, W) float32 input."""
        h = np.asarray(height, dtype=np.float32)
        known = np.isfinite(h)
        if ceiling is None:
            occluded = np.zeros_like(known)
            value = np.where(known, h, 0.0)
        else:
            c = np.asarray(ceiling, dtype=np.float32)
            if c.shape != h.shape:
                raise ValueError(f"ceiling shape {c.shape} differs from height shape {h.shape}")
            occluded = ~known & np.isfinite(c)
            value = np.where(known, h, np.where(occluded, c, 0.0))
        x = np.clip(value / self.height_scale, -self.clip, self.clip)
        return np.stack([x, known, occluded], axis=-3).astype(np.float32)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @staticmethod
    def from_json(text: str) -> InputNormalization:
        return InputNormalization(**json.loads(text))


# --- calibration --------------------------------------------------------------------------
def decision_logit(pos_weight: float) -> float:
    """Logit above which calibrated P(fail) > 0.5: ln of the fail-class weight ``pos_weight``
    (0 for an unweighted loss)."""
    return math.log(max(float(pos_weight), 1e-12))


def calibrated_probability(logits: np.ndarray, pos_weight: float) -> np.ndarray:
    """float32 P(ACE fails) = sigmoid(logits − :func:`decision_logit`): the prior-shift
    correction that turns the odds a class-weighted loss learns back into probabilities."""
    # tanh form: no overflow warning for large |z|, unlike 1 / (1 + exp(-z)). In place on one
    # copy: a heading map is 8 × 320² floats, and every temporary of that size costs page
    # faults.
    z = np.array(logits, dtype=np.float32)
    z -= np.float32(decision_logit(pos_weight))
    z *= np.float32(0.5)
    np.tanh(z, out=z)
    z += np.float32(1.0)
    z *= np.float32(0.5)
    return z


# --- metadata -----------------------------------------------------------------------------
# Version of the metadata layout below; bump when a key changes meaning.
FORMAT_VERSION = 1

PROP_PREFIX = "mlnav."
PROP_KEYS = (
    "resolution",
    "crop_size",
    "heading_convention",
    "normalization",
    "dataset_hash",
    "code_version",
    "model",
    "output",
    "format_version",
)

_EXPORT_FIX = "run `python -m pipelines.export checkpoint=<trained .ckpt> out={path}`"


class HeuristicLoadError(ValueError):
    """The heuristic file cannot be used: unreadable, not ours, or made for another map."""


class HeuristicMismatchError(HeuristicLoadError):
    """The file is valid but was made for another map (resolution, crop size, convention)."""


def output_description(crop_size: int, batch: str = "1") -> str:
    """What the network outputs, stored as ``mlnav.output``."""
    s = int(crop_size)
    return f"logits of P(ACE fails), shape ({batch}, {N_OUTPUT_CHANNELS}, {s}, {s})"


@dataclass(frozen=True)
class HeuristicMetadata:
    """What a heuristic ONNX file was trained on and how to feed it.

    ``resolution``: map cell size (m/cell); ``crop_size``: side S of the square crop (cells);
    ``normalization``: the training input transform; ``dataset_hash``: the dataset's config
    hash; ``code_version``: git commit of the training code; ``model``: architecture name;
    ``output``: description of the output tensor (filled from ``crop_size`` when empty);
    ``pos_weight``: the fail-class weight w (class-weighted BCE learns the odds of
    failing times w; :func:`calibrated_probability` divides it out); ``ace_version``: the
    version of ACE whose pass/fail labels the network learned (``mlnav.ace.ACE_VERSION`` at
    export; 0: a file from before ACE was versioned).
    """

    resolution: float
    crop_size: int
    model: str
    normalization: InputNormalization = InputNormalization()
    dataset_hash: str = ""
    code_version: str = "unknown"
    heading_convention: str = HEADING_CONVENTION
    output: str = ""
    format_version: int = FORMAT_VERSION
    pos_weight: float = 1.0
    ace_version: int = 0

    def __post_init__(self) -> None:
        if not np.isfinite(self.resolution) or self.resolution <= 0:
            raise ValueError(f"resolution must be a positive m/cell, got {self.resolution!r}")
        if int(self.crop_size) != self.crop_size or self.crop_size <= 0:
            raise ValueError(
                f"crop_size must be a positive number of cells, got {self.crop_size!r}"
            )
        object.__setattr__(self, "resolution", float(self.resolution))
        object.__setattr__(self, "crop_size", int(self.crop_size))
        if not self.output:
            object.__setattr__(self, "output", output_description(self.crop_size))
        if not np.isfinite(self.pos_weight) or self.pos_weight <= 0:
            raise ValueError(f"pos_weight must be a positive number, got {self.pos_weight!r}")
        object.__setattr__(self, "pos_weight", float(self.pos_weight))

    def to_props(self) -> dict[str, str]:
        """``{"mlnav.<key>": str}`` for ONNX ``metadata_props`` (string → string only)."""
        values = {
            "resolution": repr(self.resolution),  # repr: round-trips a float exactly
            "crop_size": str(self.crop_size),
            "heading_convention": self.heading_convention,
            "normalization": self.normalization.to_json(),
            "dataset_hash": self.dataset_hash,
            "code_version": self.code_version,
            "model": self.model,
            "output": self.output,
            "format_version": str(self.format_version),
        }
        props = {PROP_PREFIX + k: values[k] for k in PROP_KEYS}
        props[PROP_PREFIX + "pos_weight"] = repr(self.pos_weight)
        props[PROP_PREFIX + "ace_version"] = str(self.ace_version)
        return props

    @staticmethod
    def from_props(
        props: Mapping[str, str], source: str = "the heuristic file"
    ) -> HeuristicMetadata:
        """Inverse of :meth:`to_props`; raises :class:`HeuristicLoadError` naming every missing
        or unreadable key (``source`` names the file in the message)."""
        missing = [PROP_PREFIX + k for k in PROP_KEYS if PROP_PREFIX + k not in props]
        if missing:
            raise HeuristicLoadError(
                f"{source} lacks the metadata key(s) {', '.join(missing)}: it was not written by "
                "mlnav.models.export (or by an older version); re-export it with "
                "`python -m pipelines.export checkpoint=<trained .ckpt> out=<file>`"
            )
        p = {k: props[PROP_PREFIX + k] for k in PROP_KEYS}
        try:
            version = int(p["format_version"])
            if version > FORMAT_VERSION:
                raise HeuristicLoadError(
                    f"{source} has metadata format {version}, this planner reads up to "
                    f"{FORMAT_VERSION}; update the planner code or re-export with this version"
                )
            return HeuristicMetadata(
                resolution=float(p["resolution"]),
                crop_size=int(p["crop_size"]),
                model=p["model"],
                normalization=InputNormalization.from_json(p["normalization"]),
                dataset_hash=p["dataset_hash"],
                code_version=p["code_version"],
                heading_convention=p["heading_convention"],
                output=p["output"],
                format_version=version,
                # optional key: a file without it is read uncorrected (w = 1)
                pos_weight=float(props.get(PROP_PREFIX + "pos_weight", "1.0")),
                # optional key: a file without it predates ACE versions (0)
                ace_version=int(props.get(PROP_PREFIX + "ace_version", "0")),
            )
        except HeuristicLoadError:
            raise
        except (ValueError, TypeError) as e:  # json errors are ValueErrors
            raise HeuristicLoadError(f"{source} has unreadable mlnav metadata: {e}") from e


# --- the file -----------------------------------------------------------------------------
def open_session(path: str | Path, threads: int) -> Any:
    """An ONNX Runtime CPU session of ``path`` with the planner's options: ``threads``
    intra-op threads (the caller decides how many cores the heuristic takes), one operator at
    a time, all graph optimizations, errors-only logging. Reads any ONNX file (no checks)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    # One operator at a time: the CNN is a chain, parallel branches would only add threads.
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.log_severity_level = 3  # errors only: the planner log is not ORT's
    return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


@dataclass(frozen=True)
class HeuristicFile:
    """A heuristic ONNX file, opened and checked: its session, metadata and tensor names."""

    path: Path
    session: Any  # onnxruntime.InferenceSession
    metadata: HeuristicMetadata
    input_name: str
    output_name: str


def load_heuristic_file(
    path: str | Path,
    *,
    threads: int,
    expected_resolution: float | None = None,
    expected_crop_size: int | None = None,
    expected_ace_version: int | None = None,
) -> HeuristicFile:
    """Open ``path`` with :func:`open_session` and check it against the contract: metadata
    present and readable, heading convention, one (1|B, 3, S, S) input and one (1|B, 8, S, S)
    output, and, when given, ``expected_resolution`` (m/cell), ``expected_crop_size``
    (cells) and ``expected_ace_version`` (the planner's ACE: a network trained on another
    ACE's labels is stale). Raises :class:`HeuristicLoadError` (or
    :class:`HeuristicMismatchError`) naming the problem and the fix, so a bad file is refused
    instead of giving plausible garbage."""
    path = Path(path)
    if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or threads < 1:
        raise ValueError(f"threads must be a positive int (ONNX Runtime threads), got {threads!r}")
    if not path.is_file():
        raise FileNotFoundError(f"no heuristic model at {path}; " + _EXPORT_FIX.format(path=path))
    try:
        session = open_session(path, int(threads))
    except Exception as e:  # ORT raises its own pybind classes (InvalidProtobuf, Fail, ...)
        raise HeuristicLoadError(
            f"cannot load heuristic model {path}: not a valid ONNX file "
            f"({type(e).__name__}: {str(e).strip()[:300]}); re-export it: "
            + _EXPORT_FIX.format(path=path)
        ) from e
    props = session.get_modelmeta().custom_metadata_map
    metadata = HeuristicMetadata.from_props(props, source=str(path))
    _check_metadata(path, metadata, expected_resolution, expected_crop_size)
    _check_ace_version(path, metadata, expected_ace_version)
    input_name, output_name = _check_signature(path, session, metadata.crop_size)
    return HeuristicFile(path, session, metadata, input_name, output_name)


def _check_metadata(
    path: Path, m: HeuristicMetadata, resolution: float | None, crop_size: int | None
) -> None:
    if resolution is not None and not np.isclose(m.resolution, resolution, rtol=1e-6, atol=0):
        raise HeuristicMismatchError(
            f"heuristic {path} was trained on {m.resolution} m/cell maps, the planner's "
            f"map has {resolution} m/cell; export a model trained at {resolution} m/cell or "
            f"resample the map to {m.resolution} m/cell"
        )
    if crop_size is not None and m.crop_size != crop_size:
        raise HeuristicMismatchError(
            f"heuristic {path} takes {m.crop_size}×{m.crop_size}-cell crops, the planner "
            f"asks for {crop_size}×{crop_size}; set the planner's crop size to {m.crop_size} "
            f"or export a model for {crop_size}-cell crops"
        )
    if m.heading_convention != HEADING_CONVENTION:
        raise HeuristicMismatchError(
            f"heuristic {path} uses heading convention {m.heading_convention!r}, the "
            f"planner uses {HEADING_CONVENTION!r}; re-export it with this code version"
        )


def _check_ace_version(path: Path, m: HeuristicMetadata, expected: int | None) -> None:
    if expected is None or m.ace_version == expected:
        return
    made = f"ACE version {m.ace_version}" if m.ace_version else "an unversioned ACE"
    raise HeuristicMismatchError(
        f"heuristic {path} learned the pass/fail labels of {made}, the planner's ACE is "
        f"version {expected}: the file is stale. Retrain and export it with this code "
        "(`make demo`, or `dvc repro` at your scale), or check out the code it was made with "
        f"(its commit is in the file's metadata: {m.code_version})"
    )


def _check_signature(path: Path, session: Any, s: int) -> tuple[str, str]:
    """One (1|B, 3, S, S) input, one (1|B, 8, S, S) output; symbolic dims are accepted."""
    ins, outs = session.get_inputs(), session.get_outputs()
    want_in, want_out = (1, N_INPUT_CHANNELS, s, s), (1, N_OUTPUT_CHANNELS, s, s)

    def fits(shape: list, want: tuple[int, ...]) -> bool:
        return len(shape) == len(want) and all(
            not isinstance(d, int) or d == w for d, w in zip(shape, want, strict=True)
        )

    if len(ins) != 1 or len(outs) != 1 or not fits(ins[0].shape, want_in):
        got = [tuple(i.shape) for i in ins], [tuple(o.shape) for o in outs]
        raise HeuristicLoadError(
            f"heuristic {path} has inputs/outputs {got}, expected one input {want_in} "
            f"and one output {want_out} (crop size {s} from its metadata); re-export it: "
            + _EXPORT_FIX.format(path=path)
        )
    if not fits(outs[0].shape, want_out):
        raise HeuristicLoadError(
            f"heuristic {path} outputs shape {tuple(outs[0].shape)}, expected {want_out}"
        )
    return ins[0].name, outs[0].name
