"""Heuristic input normalization: numpy only, so the planner side (onnxruntime + numpy, no
torch) applies exactly what training applied. Stored with every checkpoint and ONNX file.

Input of the networks: 2 channels, (2, H, W) float32, for a rover-centric crop
- channel 0: height relative to the ground under the rover, divided by ``height_scale`` (m)
  and clipped to ±``clip``; unknown cells 0;
- channel 1: known mask (1 measured, 0 unknown).
Relative heights are already invariant to the terrain's absolute elevation; one fixed scale
(not per-sample standardization) keeps slopes comparable between samples, which ACE's pitch
and roll limits depend on.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import numpy as np

N_INPUT_CHANNELS = 2
N_OUTPUT_CHANNELS = 8  # one per heading channel k (k·45° CCW from east): logit of P(ACE fails)


@dataclass(frozen=True)
class InputNormalization:
    height_scale: float = 1.0  # m per unit
    clip: float = 4.0  # units; ±4 m covers a 16 m crop on a 25° slope

    def apply(self, height: np.ndarray) -> np.ndarray:
        """(..., H, W) relative heights (NaN = unknown) → (..., 2, H, W) float32 input."""
        h = np.asarray(height, dtype=np.float32)
        known = np.isfinite(h)
        x = np.clip(np.where(known, h, 0.0) / self.height_scale, -self.clip, self.clip)
        return np.stack([x, known.astype(np.float32)], axis=-3).astype(np.float32)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @staticmethod
    def from_json(text: str) -> InputNormalization:
        return InputNormalization(**json.loads(text))
