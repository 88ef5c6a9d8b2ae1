"""Planner-side learned heuristic: one ONNX Runtime call per planning cycle, no torch.

This module imports only numpy, the standard library and :mod:`mlnav.heuristic_contract`
(numpy + ONNX Runtime), so a flight-like planner process never loads torch.

The ONNX file (written by :func:`mlnav.models.export.export_onnx`) carries everything the
planner needs to use it correctly in its ``metadata_props``
(:class:`~mlnav.heuristic_contract.HeuristicMetadata`): map resolution, crop size, heading
convention and the input normalization the network was trained with. :class:`OnnxHeuristic`
refuses a file whose metadata does not match the planner's map instead of returning
plausible-looking garbage (:func:`~mlnav.heuristic_contract.load_heuristic_file`).

Input: one rover-centric, world-aligned crop ``height`` (S, S) float, metres relative to the
ground under the rover, NaN = unknown; row r lies north of row r - 1.
Output: (8, S, S) float32, channel k = logit of P(ACE fails) at heading k·45° CCW from east.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mlnav.heuristic_contract import (
    HeuristicMetadata,
    calibrated_probability,
    load_heuristic_file,
)


class OnnxHeuristic:
    """The learned ACE heuristic, loaded once, queried once per planning cycle.

    ``threads``: ONNX Runtime intra-op threads (required: the planner decides how many cores
    the heuristic may take from ACE and the search). ``expected_resolution`` (m/cell) and
    ``expected_crop_size`` (cells) and ``expected_ace_version`` (the labels' ACE), when
    given, must equal the file's metadata.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        threads: int,
        expected_resolution: float | None = None,
        expected_crop_size: int | None = None,
        expected_ace_version: int | None = None,
    ):
        f = load_heuristic_file(
            path,
            threads=threads,
            expected_resolution=expected_resolution,
            expected_crop_size=expected_crop_size,
            expected_ace_version=expected_ace_version,
        )
        self.path = f.path
        self._session, self._metadata = f.session, f.metadata
        self._input_name, self._output_name = f.input_name, f.output_name

    # --- queries ---------------------------------------------------------------------------
    @property
    def metadata(self) -> HeuristicMetadata:
        return self._metadata

    @property
    def session_options(self) -> Any:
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
        float32 P(ACE fails) = sigmoid(logits − ln w), w = ``metadata.pos_weight``
        (:func:`~mlnav.heuristic_contract.calibrated_probability`; C_proxy sums them)."""
        logits = self.predict_logits(height, ceiling)
        return calibrated_probability(logits, self._metadata.pos_weight)

    def __repr__(self) -> str:
        m = self._metadata
        return (
            f"OnnxHeuristic({str(self.path)!r}, model={m.model}, crop={m.crop_size}, "
            f"resolution={m.resolution} m/cell)"
        )
