"""Synthetic terrains from a config: plane + fractal relief + craters, then Golombek rocks.

``generate_terrain(spec, seed)`` is a pure function of (spec, seed), bit for bit. Every random
component draws from its own generator, derived from the seed and the preset name by a fixed
stream number (``SeedSequence([seed, crc32(spec.name)], spawn_key=(stream,))``), so changing
one component's parameters (say the rock abundance) leaves every other component's draws (the
fractal relief, the slope) unchanged, and equal seeds of two presets give unrelated terrains.
New components must take a new stream number, never reuse or renumber one.

The terrain class follows the paper (docs/concepts.md, Terrain): benign iff slope < 15° and rock
abundance k <= 0.07, complex otherwise. Slope and k are the *drawn* values of the terrain's plane
and rock population; the fractal relief is detrended, so the map's least-squares slope is the
drawn slope.

Map frame: the Grid's origin is (0, 0), the lower-left (south-west) corner; x east along
columns, y north along rows (``mlnav.grid``).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from mlnav.config import as_dict, check_keys
from mlnav.grid import Grid
from mlnav.terrain.craters import CraterParams, Craters, crater_relief, sample_craters
from mlnav.terrain.fractal import fractal_relief, planar_slope
from mlnav.terrain.rocks import RockParams, Rocks, rock_height_map, sample_rocks

# Paper's category boundary (Daftry et al., Sec. V-B): benign = slope < 15° and CFA <= 7 %.
BENIGN_MAX_SLOPE_DEG = 15.0
BENIGN_MAX_K = 0.07

PRESET_DIR = Path(__file__).resolve().parents[2] / "conf" / "terrain"

# A side of more cells than this is almost surely a typo (8192^2 float32 = 256 MiB per layer).
_MAX_CELLS_PER_SIDE = 8192

# Random stream of each component. Append new ones; never renumber (it would change terrains).
_STREAMS = {
    "slope_deg": 0,
    "slope_azimuth_deg": 1,
    "k": 2,
    "fractal.rms_height_m": 3,
    "fractal.hurst": 4,
    "fractal": 5,
    "craters": 6,
    "rocks": 7,
}

Range = tuple[float, float]  # [lo, hi]: drawn uniformly once per terrain; lo == hi: fixed


def terrain_class(slope_deg: float, k: float) -> str:
    """Paper's terrain category: "benign" iff slope < 15° and k <= 0.07, else "complex"."""
    return "benign" if slope_deg < BENIGN_MAX_SLOPE_DEG and k <= BENIGN_MAX_K else "complex"


@dataclass(frozen=True)
class FractalParams:
    """Fractal base relief (config group ``terrain.fractal``); see ``fractal_relief``."""

    enabled: bool = True
    rms_height_m: Range = (0.05, 0.05)
    hurst: Range = (0.8, 0.8)
    rolloff_wavelength_m: float = 5.0


@dataclass(frozen=True)
class TerrainSpec:
    """Everything that defines a family of synthetic terrains; a seed picks one member.

    ``slope_deg``, ``slope_azimuth_deg``, ``k`` and the fractal ``rms_height_m`` / ``hurst``
    are ranges drawn once per terrain (a config may give a number: lo == hi). Build one from
    a config with :func:`spec_from_config`, which validates every value.
    """

    name: str = "custom"
    size_m: float = 40.0  # side of the square map (m)
    resolution: float = 0.05  # m per cell (the paper's DEM resolution)
    slope_deg: Range = (0.0, 0.0)  # planar slope (deg)
    slope_azimuth_deg: Range = (0.0, 360.0)  # uphill direction, CCW from +x (deg)
    k: Range = (0.05, 0.05)  # Golombek rock abundance (total CFA)
    # "benign" | "complex": (slope, k) are drawn from their ranges until the pair falls in
    # this class of the paper (complex: steeper OR rockier); None: any pair.
    terrain_class: str | None = None
    fractal: FractalParams = field(default_factory=FractalParams)
    rocks: RockParams = field(default_factory=RockParams)
    craters: CraterParams = field(default_factory=CraterParams)

    @property
    def cells_per_side(self) -> int:
        return int(round(self.size_m / self.resolution))


@dataclass(frozen=True, eq=False)
class TerrainMeta:
    """What was drawn for one terrain: enough to name, classify and redraw it."""

    seed: int
    preset: str
    slope_deg: float
    slope_azimuth_deg: float  # uphill direction, CCW from +x, in [0, 360)
    k: float  # rock abundance of the rocks on the map (0.0 when rocks are disabled)
    terrain_class: str  # "benign" | "complex"
    rms_height_m: float  # fractal relief rms (0.0 when disabled)
    hurst: float
    rocks: Rocks  # rocks whose footprint may touch the map (centres can lie just outside)
    craters: Craters

    def summary(self) -> dict[str, Any]:
        """Scalar fields only, e.g. for HDF5 attributes or a results table."""
        scalars = {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if f.name not in ("rocks", "craters")
        }
        return {**scalars, "n_rocks": len(self.rocks), "n_craters": len(self.craters)}


@dataclass(frozen=True)
class Terrain:
    """A generated terrain: the heightmap (origin (0, 0); layer "rock_height") and its meta."""

    grid: Grid
    meta: TerrainMeta


def _stream(seed: int, preset: str, component: str) -> np.random.Generator:
    """Generator of one component; the preset name is entropy too, so that seed 5 of
    "benign" and seed 5 of "complex" are unrelated terrains (not the same fractal, scaled)."""
    entropy = [seed, zlib.crc32(preset.encode())]
    return np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(_STREAMS[component],)))


def _draw(value: Range | float, stream: Callable[[str], np.random.Generator], name: str) -> float:
    lo, hi = (value, value) if np.isscalar(value) else value
    if lo == hi:
        return float(lo)
    return float(stream(name).uniform(lo, hi))


def _draw_class(spec: TerrainSpec, stream: Callable[[str], np.random.Generator]):
    """(slope_deg, k) drawn from the spec's ranges, until they fall in ``spec.terrain_class``
    (rejection sampling: the class's share of the ranges' box, uniformly)."""
    if spec.terrain_class is None:
        return _draw(spec.slope_deg, stream, "slope_deg"), _draw(spec.k, stream, "k")
    rng_s, rng_k = stream("slope_deg"), stream("k")
    for _ in range(10_000):
        slope = float(rng_s.uniform(*spec.slope_deg))
        k = float(rng_k.uniform(*spec.k))
        if terrain_class(slope, k) == spec.terrain_class:
            return slope, k
    raise ValueError(
        f"terrain {spec.name!r}: slope_deg {spec.slope_deg} and k {spec.k} (almost) never give "
        f"a {spec.terrain_class} terrain; widen the ranges or drop terrain_class"
    )


def generate_terrain(spec: TerrainSpec, seed: int) -> Terrain:
    """Draw one terrain of family ``spec`` from ``seed`` (a non-negative int), reproducibly.

    Height = plane + detrended fractal relief + craters (the base), then rocks draped on the
    base and max-composited. Craters and rocks are sampled over the map enlarged by their
    largest reach, so that the edge cells see the same density as the interior.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    stream = partial(_stream, seed, spec.name)
    res = spec.resolution
    n = spec.cells_per_side
    shape = (n, n)
    size = n * res  # the map side actually covered by whole cells

    slope, k = _draw_class(spec, stream)
    azimuth = _draw(spec.slope_azimuth_deg, stream, "slope_azimuth_deg") % 360.0

    base = planar_slope(shape, res, slope, azimuth)
    rms, hurst = 0.0, 0.0
    if spec.fractal.enabled:
        rms = _draw(spec.fractal.rms_height_m, stream, "fractal.rms_height_m")
        hurst = _draw(spec.fractal.hurst, stream, "fractal.hurst")
        base += fractal_relief(
            shape, res, rms, hurst, stream("fractal"), spec.fractal.rolloff_wavelength_m
        )

    craters = Craters.empty()
    if spec.craters.enabled:
        pad = 1.5 * spec.craters.d_max_m  # ejecta reach 3 radii
        extent = (-pad, size + pad, -pad, size + pad)
        craters = sample_craters(extent, stream("craters"), spec.craters)
        base += crater_relief(shape, res, (0.0, 0.0), craters)

    rocks = Rocks.empty()
    rock_height = np.zeros(shape, dtype=np.float32)
    if spec.rocks.enabled:
        pad = 0.5 * spec.rocks.d_max_m * np.sqrt(spec.rocks.aspect_ratio[1])  # largest semi-axis
        rocks = sample_rocks(k, (-pad, size + pad, -pad, size + pad), stream("rocks"), spec.rocks)
        a = rocks.semi_major
        touches = (
            (rocks.x + a > 0) & (rocks.x - a < size) & (rocks.y + a > 0) & (rocks.y - a < size)
        )
        rocks = rocks.select(touches)
        rock_height = rock_height_map(shape, res, (0.0, 0.0), rocks)
    else:
        k = 0.0

    height = (base + rock_height).astype(np.float32)
    grid = Grid(height, res, (0.0, 0.0), layers={"rock_height": rock_height})
    meta = TerrainMeta(
        seed=seed,
        preset=spec.name,
        slope_deg=slope,
        slope_azimuth_deg=azimuth,
        k=k,
        terrain_class=terrain_class(slope, k),
        rms_height_m=rms,
        hurst=hurst,
        rocks=rocks,
        craters=craters,
    )
    return Terrain(grid, meta)


# --- config -> spec ----------------------------------------------------------------------


# Members of the Hydra ``terrain`` group that are not synthetic presets, read by
# pipelines.evaluate: a real DEM, the real-terrain suite (windows of DEMs) and the Monte Carlo
# suite (a list of presets).
TERRAIN_SOURCES = ("dem", "real", "suite")


def available_presets() -> list[str]:
    """Names of the synthetic terrain presets in ``conf/terrain/``."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml") if p.stem not in TERRAIN_SOURCES)


def load_preset(name: str, **overrides: Any) -> TerrainSpec:
    """Spec of preset ``conf/terrain/<name>.yaml``; keyword overrides replace top-level keys."""
    from omegaconf import OmegaConf

    path = PRESET_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(
            f"unknown terrain preset {name!r}; valid presets: {', '.join(available_presets())}"
        )
    cfg = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    cfg.update(overrides)
    return spec_from_config(cfg)


def spec_from_config(cfg: Any) -> TerrainSpec:
    """Validated ``TerrainSpec`` from a terrain config (DictConfig or dict).

    Accepts the ``terrain`` group itself or a root config holding it under ``terrain``.
    Missing keys take the dataclass defaults; unknown keys, wrong types and out-of-range values
    raise ``ValueError`` naming the key (``terrain.rocks.d_min_m``) and how to fix it.
    """
    cfg = _to_plain_dict(cfg)
    if isinstance(cfg.get("terrain"), Mapping):  # a root config (TerrainSpec has no such key)
        cfg = _to_plain_dict(cfg["terrain"])
    _reject_unknown(cfg, TerrainSpec, "terrain")
    d = TerrainSpec()
    size_m = _number(cfg, "size_m", d.size_m, "terrain", positive=True)
    resolution = _number(cfg, "resolution", d.resolution, "terrain", positive=True)
    cells = int(round(size_m / resolution))
    if cells < 2 or cells > _MAX_CELLS_PER_SIDE:
        raise ValueError(
            f"terrain.size_m / terrain.resolution = {size_m} / {resolution} = {cells} cells per "
            f"side, outside [2, {_MAX_CELLS_PER_SIDE}]; check the units (size_m in metres, "
            "resolution in metres per cell, e.g. size_m: 40, resolution: 0.05)"
        )
    name = cfg.get("name", d.name)
    if not isinstance(name, str) or not name:
        raise ValueError(f"terrain.name must be a non-empty string, got {name!r}")
    wanted = cfg.get("terrain_class", d.terrain_class)
    if wanted not in (None, "benign", "complex"):
        raise ValueError(f"terrain.terrain_class must be benign, complex or null, got {wanted!r}")
    return TerrainSpec(
        name=name,
        terrain_class=wanted,
        size_m=size_m,
        resolution=resolution,
        slope_deg=_range(
            cfg,
            "slope_deg",
            d.slope_deg,
            "terrain",
            lo_min=0.0,
            hi_below=90.0,
            fix="a slope in degrees, 0 <= slope < 90, e.g. 10 or [0, 25]",
        ),
        slope_azimuth_deg=_range(
            cfg,
            "slope_azimuth_deg",
            d.slope_azimuth_deg,
            "terrain",
            fix="an uphill direction in degrees, e.g. 90 or [0, 360]",
        ),
        k=_range(
            cfg,
            "k",
            d.k,
            "terrain",
            lo_above=0.0,
            hi_below=1.0,
            fix="a rock abundance (cumulative fractional area) 0 < k < 1, e.g. 0.05 or "
            "[0.02, 0.07]; to drop rocks set rocks.enabled: false",
        ),
        fractal=_fractal_params(cfg.get("fractal", {})),
        rocks=rock_params_from_config(cfg.get("rocks", {})),
        craters=_crater_params(cfg.get("craters", {})),
    )


def _fractal_params(cfg: Any) -> FractalParams:
    key = "terrain.fractal"
    cfg = _section(cfg, key, FractalParams)
    d = FractalParams()
    return FractalParams(
        enabled=_flag(cfg, "enabled", d.enabled, key),
        rms_height_m=_range(
            cfg,
            "rms_height_m",
            d.rms_height_m,
            key,
            lo_min=0.0,
            fix="an rms height in metres >= 0, e.g. 0.05",
        ),
        hurst=_range(
            cfg,
            "hurst",
            d.hurst,
            key,
            lo_above=0.0,
            hi_max=1.0,
            fix="a Hurst exponent 0 < H <= 1, e.g. 0.8",
        ),
        rolloff_wavelength_m=_number(
            cfg, "rolloff_wavelength_m", d.rolloff_wavelength_m, key, positive=True
        ),
    )


def rock_params_from_config(cfg: Any) -> RockParams:
    """Validated ``RockParams`` from a ``terrain.rocks`` mapping (missing keys: defaults)."""
    key = "terrain.rocks"
    cfg = _section(cfg, key, RockParams)
    d = RockParams()
    d_min = _number(cfg, "d_min_m", d.d_min_m, key, positive=True)
    d_max = _number(cfg, "d_max_m", d.d_max_m, key, positive=True)
    if d_max <= d_min:
        raise ValueError(
            f"{key}.d_max_m ({d_max}) must be larger than {key}.d_min_m ({d_min}); "
            "e.g. d_min_m: 0.1, d_max_m: 3.0"
        )
    n_bins = cfg.get("n_bins", d.n_bins)
    if isinstance(n_bins, bool) or not isinstance(n_bins, int) or n_bins < 1:
        raise ValueError(f"{key}.n_bins must be a positive integer, got {n_bins!r}; e.g. 60")
    return RockParams(
        enabled=_flag(cfg, "enabled", d.enabled, key),
        d_min_m=d_min,
        d_max_m=d_max,
        n_bins=n_bins,
        height_ratio=_range(
            cfg,
            "height_ratio",
            d.height_ratio,
            key,
            lo_above=0.0,
            fix="visible height / diameter, e.g. [0.25, 0.5]",
        ),
        burial_ratio=_range(
            cfg,
            "burial_ratio",
            d.burial_ratio,
            key,
            lo_min=0.0,
            hi_below=1.0,
            fix="ellipsoid centre depth / vertical semi-axis in [0, 1), e.g. [0.0, 0.5]",
        ),
        aspect_ratio=_range(
            cfg,
            "aspect_ratio",
            d.aspect_ratio,
            key,
            lo_min=1.0,
            fix="footprint major / minor axis >= 1, e.g. [1.0, 1.5]",
        ),
    )


def _crater_params(cfg: Any) -> CraterParams:
    key = "terrain.craters"
    cfg = _section(cfg, key, CraterParams)
    d = CraterParams()
    d_min = _number(cfg, "d_min_m", d.d_min_m, key, positive=True)
    d_max = _number(cfg, "d_max_m", d.d_max_m, key, positive=True)
    if d_max <= d_min:
        raise ValueError(
            f"{key}.d_max_m ({d_max}) must be larger than {key}.d_min_m ({d_min}); "
            "e.g. d_min_m: 1.0, d_max_m: 8.0"
        )
    density = _number(cfg, "density_per_100m2", d.density_per_100m2, key)
    if density < 0:
        raise ValueError(
            f"{key}.density_per_100m2 must be >= 0, got {density}; to drop craters set "
            f"{key}.enabled: false"
        )
    return CraterParams(
        enabled=_flag(cfg, "enabled", d.enabled, key),
        density_per_100m2=density,
        d_min_m=d_min,
        d_max_m=d_max,
        sfd_exponent=_number(cfg, "sfd_exponent", d.sfd_exponent, key, positive=True),
        depth_ratio=_range(
            cfg,
            "depth_ratio",
            d.depth_ratio,
            key,
            lo_above=0.0,
            fix="bowl depth / diameter, e.g. [0.05, 0.15]",
        ),
        rim_height_ratio=_range(
            cfg,
            "rim_height_ratio",
            d.rim_height_ratio,
            key,
            lo_min=0.0,
            fix="rim height / diameter, e.g. [0.01, 0.04]",
        ),
    )


# --- validation helpers ------------------------------------------------------------------


def _to_plain_dict(cfg: Any) -> dict[str, Any]:
    return as_dict(cfg, "terrain")


def _section(cfg: Any, key: str, params_type: type) -> dict[str, Any]:
    if cfg is None:
        return {}
    if not isinstance(cfg, Mapping):
        raise ValueError(f"{key} must be a mapping of parameters, got {cfg!r}")
    _reject_unknown(cfg, params_type, key)
    return dict(cfg)


def _reject_unknown(cfg: Mapping, params_type: type, key: str) -> None:
    check_keys(cfg, (f.name for f in fields(params_type)), key)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and np.isfinite(value)


def _number(cfg: Mapping, name: str, default: float, key: str, positive: bool = False) -> float:
    value = cfg.get(name, default)
    if not _is_number(value):
        raise ValueError(f"{key}.{name} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{key}.{name} must be > 0, got {value!r}; give a positive value")
    return float(value)


def _flag(cfg: Mapping, name: str, default: bool, key: str) -> bool:
    value = cfg.get(name, default)
    if not isinstance(value, bool):
        raise ValueError(f"{key}.{name} must be true or false, got {value!r}")
    return value


def _range(
    cfg: Mapping,
    name: str,
    default: Range,
    key: str,
    fix: str = "",
    lo_min: float | None = None,
    lo_above: float | None = None,
    hi_max: float | None = None,
    hi_below: float | None = None,
) -> Range:
    """A number or a [lo, hi] pair, as (lo, hi), with bounds checked; ValueError says the fix."""
    value = cfg.get(name, default)
    where = f"{key}.{name}"
    if _is_number(value):
        lo = hi = float(value)
    elif isinstance(value, list | tuple) and len(value) == 2 and all(map(_is_number, value)):
        lo, hi = float(value[0]), float(value[1])
        if lo > hi:
            raise ValueError(f"{where} = [{lo}, {hi}] has lo > hi; write it as [{hi}, {lo}]")
    else:
        raise ValueError(f"{where} must be a number or a [lo, hi] pair, got {value!r}; {fix}")
    bad = (
        (lo_min is not None and lo < lo_min)
        or (lo_above is not None and lo <= lo_above)
        or (hi_max is not None and hi > hi_max)
        or (hi_below is not None and hi >= hi_below)
    )
    if bad:
        raise ValueError(f"{where} = {value!r} is out of range; use {fix}")
    return (lo, hi)
