"""Seeds of the terrains each stage draws, derived from the stage's base seed alone.

Training terrains (the dataset) and test terrains (the Monte Carlo) come from separate
derivations, so a test terrain is a training terrain only by an explicit seed collision,
which :func:`mlnav.sim.montecarlo.check_disjoint_from_training` refuses. Both derivations are
stable across versions: changing one changes every dataset or every Table I.
"""

from __future__ import annotations

import zlib

import numpy as np


def dataset_terrain_seed(base_seed: int, index: int) -> int:
    """Seed of terrain ``index`` of a dataset with ``base_seed`` (stable across versions)."""
    return int(np.random.SeedSequence([base_seed, index]).generate_state(1, np.uint64)[0] >> 1)


def eval_terrain_seed(base_seed: int, preset: str, index: int) -> int:
    """Seed of test terrain ``index`` of ``preset`` (stable across versions)."""
    entropy = [base_seed, zlib.crc32(preset.encode()), index]
    return int(np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0] >> 1)
