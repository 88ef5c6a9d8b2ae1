# A real DEM as the simulator's ground truth (pipelines.evaluate or pipelines.drive
# terrain=dem, docs/concepts.md):
#   python -m pipelines.evaluate terrain=dem terrain.path=/abs/dem.tif \
#       terrain.rocks.k=0.05 experiment=mlnav_dagger
#   python -m pipelines.drive terrain=dem terrain.path=/abs/dem.tif 'terrain.crop=[0,0,70,70]' \
#       terrain.rocks.k=0.05 experiment=baseline
# A window of the file is read (optional: crop in its local frame, or window in its CRS),
# resampled to target_resolution (bilinear when refining: metre-scale DEMs carry no rocks, so
# overlay them) and driven like a synthetic terrain; start/goal pairs are sampled on it
# (eval.pairs_per_terrain) or given (eval.pairs: [[start_x, start_y, start_psi, goal_x,
# goal_y], ...], metres, radians, in the local frame; for one drive drive.start, drive.goal).
name: dem
path: ???               # anything GDAL reads (GeoTIFF, COG, PDS3 .IMG/.LBL, ...) or .npy;
                        # absolute, or relative to the directory the command runs in
resolution: null        # m/cell: required for .npy and degree/ungeoreferenced rasters, else read
nodata: null            # a height meaning "no data" besides the cells the file masks
crop: null              # [x0, y0, width, height] in m from the file's south-west corner; the
                        # window keeps those coordinates (eval.pairs are in this frame)
window: null            # or [left, bottom, right, top] in the file's CRS (m): the same window
target_resolution: 0.05 # the simulator's m/cell (the paper's DEM resolution)
max_cells: 4000000      # refuse windows bigger than this at target_resolution (100 m x 100 m)
rocks:
  k: null               # Golombek abundance of rocks overlaid on the DEM; null = none
rock_seed: 0
