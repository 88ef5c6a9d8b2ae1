# Hand-made gradient heuristic (Abcouwer et al. 2020): Sobel slope of the heights, averaged
# over the rover's footprint, divided by a slope limit; heading-independent.
kind: sobel
crop_size: ${oc.select:dataset.crop_size,320}
# m/cell of the map the planner sees: the terrain resolution (a DEM: its target resolution).
resolution: ${oc.select:terrain.target_resolution,${oc.select:terrain.resolution,0.05}}
slope_limit_deg: 25.0           # score 1 at ACE's pitch/roll limit (conf/rover)
footprint_m: 2.0                # square the score is filtered over (≈ wheelbase); 0: per cell
footprint_filter: mean          # mean (graded) or max (any steep cell under the rover)
unknown_score: 0.5              # unknown cells, and cells whose 3×3 stencil touches one
