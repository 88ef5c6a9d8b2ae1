# The true 8-heading ACE map of the perceived crop (0/1): the lower bound a learned heuristic
# can approach. Costs one whole 8-heading Ace.map per planning cycle (benchmarks/bench_ace.py).
kind: oracle
crop_size: ${oc.select:dataset.crop_size,320}     # cells; the learned model's crop
# m/cell of the map the planner sees, ACE's: the terrain resolution (a DEM: its target one).
resolution: ${oc.select:terrain.target_resolution,${oc.select:terrain.resolution,0.05}}
heading_interpolation: nearest  # nearest channel; linear: between the two nearest channels
