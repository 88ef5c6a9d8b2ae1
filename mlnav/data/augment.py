"""Heading-aware augmentation of (map, 8-heading label) pairs, in the world frame.

Arrays are (..., H, W) with rows growing north (docs/concepts.md, Conventions), so a picture drawn
with ``origin="lower"`` is the world seen from above. Transforming the terrain moves each heading
channel to the channel of the transformed heading:

=====================  =============================  =======================
transform              world                          heading channel k →
=====================  =============================  =======================
``rot90`` (n times)    rotate by n·90° CCW            (k + 2n) mod 8
``flip_ns``            mirror north ↔ south (y → -y)  (-k) mod 8
``flip_ew``            mirror east ↔ west (x → -x)    (4 - k) mod 8
=====================  =============================  =======================

The rover is left-right symmetric, so ACE of the transformed map equals the transformed ACE
map (tested against ACE recomputed on the transformed map; cells whose wheel offset is an
exact half cell can differ by the cell-edge convention).
"""

from __future__ import annotations

import numpy as np

N_HEADINGS = 8


def rot90_map(a: np.ndarray, n: int = 1) -> np.ndarray:
    """Rotate a (..., H, W) map by n·90° counter-clockwise in the world (rows grow north).

    With rows growing north, ``np.rot90`` with a positive k would turn the world clockwise:
    so the world's CCW turn is ``k = -n``.
    """
    return np.rot90(a, k=-n, axes=(-2, -1))


def flip_ns_map(a: np.ndarray) -> np.ndarray:
    """Mirror north ↔ south (y → -y): reverse the rows."""
    return a[..., ::-1, :]


def flip_ew_map(a: np.ndarray) -> np.ndarray:
    """Mirror east ↔ west (x → -x): reverse the columns."""
    return a[..., :, ::-1]


def heading_permutation(rot90: int = 0, flip_ns: bool = False) -> np.ndarray:
    """``perm`` such that new_label[perm[k]] = old_label[k] for the combined transform
    (first mirror north-south if asked, then rotate ``rot90`` times 90° CCW)."""
    k = np.arange(N_HEADINGS)
    if flip_ns:
        k = (-k) % N_HEADINGS
    return (k + 2 * rot90) % N_HEADINGS


def transform_map(x: np.ndarray, rot90: int = 0, flip_ns: bool = False) -> np.ndarray:
    """Apply the world transform to (..., H, W) maps (no channel meaning): a contiguous copy."""
    if flip_ns:
        x = flip_ns_map(x)
    return np.ascontiguousarray(rot90_map(x, rot90))


def transform_labels(labels: np.ndarray, rot90: int = 0, flip_ns: bool = False) -> np.ndarray:
    """Apply the world transform to per-heading arrays (8, H, W): move the cells, then the
    heading channels."""
    moved = transform_map(labels, rot90, flip_ns)
    out = np.empty_like(moved)
    out[heading_permutation(rot90, flip_ns)] = moved
    return out


def transform_pair(
    x: np.ndarray, labels: np.ndarray, rot90: int = 0, flip_ns: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """The same world transform on input maps ``x`` (C, H, W) and labels (8, H, W).

    The 8 group elements (4 rotations × optional mirror) cover every symmetry of the square;
    the east-west mirror is flip_ns followed by a half turn.
    """
    return transform_map(x, rot90, flip_ns), transform_labels(labels, rot90, flip_ns)
