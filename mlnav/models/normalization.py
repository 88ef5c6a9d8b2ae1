"""Heuristic input normalization: numpy only, so the planner side (onnxruntime + numpy, no
torch) applies exactly what training applied. Stored with every checkpoint and ONNX file.

Input of the networks: 3 channels, (3, H, W) float32, for a rover-centric crop
- channel 0: height relative to the ground under the rover, divided by ``height_scale`` (m)
  and clipped to ±``clip``; on an occluded cell its ceiling (the camera's sight line passed
  over it: the terrain there is no higher), the same way; other unknown cells 0;
- channel 1: known mask (1 measured, 0 unknown);
- channel 2: occluded mask (1 where channel 0 holds a ceiling).
ACE bridges occluded slivers under a wheel using the ceiling, so the labels depend on it:
on the demo dataset ACE without the ceiling layer agrees with the labels on only 11-30 % of
the footprint-mask cells, with it on 100 % (``benchmarks/bench_label_information.py``).
The three channels carry everything ACE reads. Relative heights are already invariant to the
terrain's absolute elevation; one fixed scale (not per-sample standardization) keeps slopes
comparable between samples, which ACE's pitch and roll limits depend on.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import numpy as np

N_INPUT_CHANNELS = 3  # height-or-ceiling, known, occluded
N_OUTPUT_CHANNELS = 8  # one per heading channel k (k·45° CCW from east): logit of P(ACE fails)


@dataclass(frozen=True)
class InputNormalization:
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
