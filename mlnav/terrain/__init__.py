"""Synthetic and real terrain (docs/concepts.md, Terrain): fractal relief, planar slope, Golombek
rocks, craters, named presets (``conf/terrain/*.yaml``), a DEM loader, and the terrain seeds of the
dataset and of the Monte Carlo. Every map is a ``mlnav.grid.Grid``."""

from mlnav.terrain.craters import CraterParams, Craters, crater_relief, sample_craters
from mlnav.terrain.dem import DemError, DemInfo, load_dem, overlay_rocks, read_dem
from mlnav.terrain.fractal import fit_plane_slope, fractal_relief, planar_slope
from mlnav.terrain.rocks import (
    RockParams,
    Rocks,
    cumulative_fractional_area,
    q_of_k,
    rasterize_rocks,
    rock_height_map,
    sample_rocks,
)
from mlnav.terrain.seeds import dataset_terrain_seed, eval_terrain_seed
from mlnav.terrain.synthetic import (
    BENIGN_MAX_K,
    BENIGN_MAX_SLOPE_DEG,
    FractalParams,
    Terrain,
    TerrainMeta,
    TerrainSpec,
    available_presets,
    generate_terrain,
    load_preset,
    spec_from_config,
    terrain_class,
)

__all__ = [
    "BENIGN_MAX_K",
    "BENIGN_MAX_SLOPE_DEG",
    "CraterParams",
    "Craters",
    "DemError",
    "DemInfo",
    "FractalParams",
    "RockParams",
    "Rocks",
    "Terrain",
    "TerrainMeta",
    "TerrainSpec",
    "available_presets",
    "crater_relief",
    "dataset_terrain_seed",
    "cumulative_fractional_area",
    "eval_terrain_seed",
    "fit_plane_slope",
    "fractal_relief",
    "generate_terrain",
    "load_dem",
    "load_preset",
    "overlay_rocks",
    "planar_slope",
    "q_of_k",
    "rasterize_rocks",
    "read_dem",
    "rock_height_map",
    "sample_craters",
    "sample_rocks",
    "spec_from_config",
    "terrain_class",
]
