# The real-terrain suite (pipelines.evaluate terrain=real; mlnav/terrain/real.py): windows of
# real DEMs, each its own test terrain of class dem:<name>, pooled as class real.
#   python -m pipelines.evaluate terrain=real experiment=mlnav_dagger [scale=demo]
# Nothing on this suite is used for training or tuning: a held-out test of synthetic-to-real
# transfer. Each window is loaded like terrain=dem (conf/terrain/dem.yaml): read, resampled to
# target_resolution and overlaid with Golombek rocks of abundance k (the fraction of the
# ground rocks cover; a metre-scale DEM carries none; null = none), drawn from the window's
# seed, which also draws its start/goal pairs (n_pairs of them, eval's distances and edge
# margin), or explicit pairs: [[sx, sy, spsi, gx, gy], ...] (m, rad, in the file's frame,
# which a crop keeps). A window is crop: [x0, y0, width, height] (m from the file's south-west
# corner) or window: [left, bottom, right, top] (the file's CRS); resolution and nodata as in
# dem.yaml. A relative path resolves from the directory the command runs in (the repo root).
# Slopes: np.gradient of the window's 1 m heights, median and 90th percentile.
name: real
resolution: null          # each window's file gives its own
target_resolution: 0.05   # the simulator's m/cell
max_cells: 4000000        # per window at target_resolution (100 m x 100 m)
windows:
  # Gale crater, 1 m HiRISE-derived DEM on Curiosity's traverse (shared/data/mars_dem/
  # gale_hirise_1m/README.md); windows avoid the mosaic seam near y = 190 m.
  - name: gale_gentle     # median slope 2.9°, p90 4.6°, relief 2.8 m
    path: ../shared/data/mars_dem/gale_hirise_1m/missionDEM.tif
    crop: [20, 240, 70, 70]
    k: 0.05
    n_pairs: 5
    seed: 290001
  - name: gale_moderate   # median slope 5.7°, p90 9.8°, relief 6.2 m
    path: ../shared/data/mars_dem/gale_hirise_1m/missionDEM.tif
    crop: [200, 230, 70, 70]
    k: 0.05
    n_pairs: 5
    seed: 290002
  - name: gale_rough      # median slope 9.6°, p90 14.7°, relief 10.2 m
    path: ../shared/data/mars_dem/gale_hirise_1m/missionDEM.tif
    crop: [70, 60, 70, 70]
    k: 0.05
    n_pairs: 5
    seed: 290003
  - name: gale_steep      # median slope 12.5°, p90 21.4°, relief 15.2 m
    path: ../shared/data/mars_dem/gale_hirise_1m/missionDEM.tif
    crop: [180, 60, 70, 70]
    k: 0.05
    n_pairs: 5
    seed: 290004
