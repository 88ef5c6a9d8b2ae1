"""Planner-side learned heuristic: one ONNX Runtime call per planning cycle, no torch.

This module imports only numpy, onnxruntime, the standard library and the numpy-only
:mod:`mlnav.models.normalization`, so a flight-like planner process never loads torch.

The ONNX file (written by :func:`mlnav.models.export.export_onnx`) carries everything the
planner needs to use it correctly in its ``metadata_props`` (:class:`HeuristicMetadata`):
map resolution, crop size, heading convention and the input normalization the network was
trained with. :class:`OnnxHeuristic` refuses a file whose metadata does not match the
planner's map instead of returning plausible-looking garbage.

Input: one rover-centric, world-aligned crop ``height`` (S, S) float, metres relative to the
ground under the rover, NaN = unknown; row r lies north of row r - 1.
Output: (8, S, S) float32, channel k = logit of P(ACE fails) at heading k·45° CCW from east.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime as ort

from mlnav.grid import HEADING_CONVENTION
from mlnav.models.normalization import N_INPUT_CHANNELS, N_OUTPUT_CHANNELS, InputNormalization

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
    ``pos_weight``: the fail-class weight of the training loss (class-weighted BCE learns the
    odds of failing times ``pos_weight``; :meth:`OnnxHeuristic.predict_proba` divides it out).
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
                # optional: files exported before it was stored were trained unweighted or
                # are read uncorrected, as they were
                pos_weight=float(props.get(PROP_PREFIX + "pos_weight", "1.0")),
            )
        except HeuristicLoadError:
            raise
        except (ValueError, TypeError) as e:  # json errors are ValueErrors
            raise HeuristicLoadError(f"{source} has unreadable mlnav metadata: {e}") from e


class OnnxHeuristic:
    """The learned ACE heuristic, loaded once, queried once per planning cycle.

    ``threads``: ONNX Runtime intra-op threads (required: the planner decides how many cores
    the heuristic may take from ACE and the search). ``expected_resolution`` (m/cell) and
    ``expected_crop_size`` (cells), when given, must equal the file's metadata.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        threads: int,
        expected_resolution: float | None = None,
        expected_crop_size: int | None = None,
    ):
        self.path = Path(path)
        if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or threads < 1:
            raise ValueError(
                f"threads must be a positive int (ONNX Runtime threads), got {threads!r}"
            )
        if not self.path.is_file():
            raise FileNotFoundError(
                f"no heuristic model at {self.path}; " + _EXPORT_FIX.format(path=self.path)
            )
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads)
        # One operator at a time: the CNN is a chain, parallel branches would only add threads.
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3  # errors only: the planner log is not ORT's
        try:
            self._session = ort.InferenceSession(
                str(self.path), sess_options=opts, providers=["CPUExecutionProvider"]
            )
        except Exception as e:  # ORT raises its own pybind classes (InvalidProtobuf, Fail, ...)
            raise HeuristicLoadError(
                f"cannot load heuristic model {self.path}: not a valid ONNX file "
                f"({type(e).__name__}: {str(e).strip()[:300]}); re-export it: "
                + _EXPORT_FIX.format(path=self.path)
            ) from e
        props = self._session.get_modelmeta().custom_metadata_map
        self._metadata = HeuristicMetadata.from_props(props, source=str(self.path))
        self._check_metadata(expected_resolution, expected_crop_size)
        self._input_name, self._output_name = self._check_signature()

    # --- checks ----------------------------------------------------------------------------
    def _check_metadata(self, resolution: float | None, crop_size: int | None) -> None:
        m = self._metadata
        if resolution is not None and not np.isclose(m.resolution, resolution, rtol=1e-6, atol=0):
            raise HeuristicMismatchError(
                f"heuristic {self.path} was trained on {m.resolution} m/cell maps, the planner's "
                f"map has {resolution} m/cell; export a model trained at {resolution} m/cell or "
                f"resample the map to {m.resolution} m/cell"
            )
        if crop_size is not None and m.crop_size != crop_size:
            raise HeuristicMismatchError(
                f"heuristic {self.path} takes {m.crop_size}×{m.crop_size}-cell crops, the planner "
                f"asks for {crop_size}×{crop_size}; set the planner's crop size to {m.crop_size} "
                f"or export a model for {crop_size}-cell crops"
            )
        if m.heading_convention != HEADING_CONVENTION:
            raise HeuristicMismatchError(
                f"heuristic {self.path} uses heading convention {m.heading_convention!r}, the "
                f"planner uses {HEADING_CONVENTION!r}; re-export it with this code version"
            )

    def _check_signature(self) -> tuple[str, str]:
        """One (1|B, 2, S, S) input, one (1|B, 8, S, S) output; symbolic dims are accepted."""
        ins, outs = self._session.get_inputs(), self._session.get_outputs()
        s = self._metadata.crop_size
        want_in, want_out = (1, N_INPUT_CHANNELS, s, s), (1, N_OUTPUT_CHANNELS, s, s)

        def fits(shape: list, want: tuple[int, ...]) -> bool:
            return len(shape) == len(want) and all(
                not isinstance(d, int) or d == w for d, w in zip(shape, want, strict=True)
            )

        if len(ins) != 1 or len(outs) != 1 or not fits(ins[0].shape, want_in):
            got = [tuple(i.shape) for i in ins], [tuple(o.shape) for o in outs]
            raise HeuristicLoadError(
                f"heuristic {self.path} has inputs/outputs {got}, expected one input {want_in} "
                f"and one output {want_out} (crop size {s} from its metadata); re-export it: "
                + _EXPORT_FIX.format(path=self.path)
            )
        if not fits(outs[0].shape, want_out):
            raise HeuristicLoadError(
                f"heuristic {self.path} outputs shape {tuple(outs[0].shape)}, expected {want_out}"
            )
        return ins[0].name, outs[0].name

    # --- queries ---------------------------------------------------------------------------
    @property
    def metadata(self) -> HeuristicMetadata:
        return self._metadata

    @property
    def session_options(self) -> ort.SessionOptions:
        """The options the session runs with (threads, execution mode, optimization level)."""
        return self._session.get_session_options()

    def predict_logits(self, height: np.ndarray, ceiling: np.ndarray | None = None) -> np.ndarray:
        """(S, S) relative heights (m, NaN unknown) and optional relative ceilings of the
        occluded cells (the map's ``ceiling`` layer minus the same reference; NaN none) →
        (8, S, S) float32 logits of P(ACE fails), channel k at heading k·45° CCW from east;
        same cell layout as ``height``."""
        h = np.asarray(height)
        s = self._metadata.crop_size
        if h.shape != (s, s):
            raise ValueError(
                f"heuristic {self.path} takes one ({s}, {s}) height crop "
                f"({s * self._metadata.resolution:g} m at {self._metadata.resolution} m/cell), "
                f"got shape {h.shape}; crop with Grid.crop_centered(x, y, {s})"
            )
        x = self._metadata.normalization.apply(h, ceiling)[None]  # (1, 3, S, S) float32
        (logits,) = self._session.run([self._output_name], {self._input_name: x})
        return np.asarray(logits[0], dtype=np.float32)

    def predict_proba(self, height: np.ndarray, ceiling: np.ndarray | None = None) -> np.ndarray:
        """(S, S) relative heights (and ceilings, as :meth:`predict_logits`) → (8, S, S)
        float32 P(ACE fails) = sigmoid(logits − log w),
        w = ``metadata.pos_weight``: the prior-shift correction that turns the odds a
        class-weighted loss learns back into calibrated probabilities (C_proxy sums them)."""
        z = self.predict_logits(height, ceiling) - np.float32(math.log(self._metadata.pos_weight))
        # tanh form: no overflow warning for large |z|, unlike 1 / (1 + exp(-z)).
        return (0.5 * (np.tanh(0.5 * z) + 1.0)).astype(np.float32)

    def __repr__(self) -> str:
        m = self._metadata
        return (
            f"OnnxHeuristic({str(self.path)!r}, model={m.model}, crop={m.crop_size}, "
            f"resolution={m.resolution} m/cell)"
        )
