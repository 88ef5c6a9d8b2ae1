# The true 8-heading ACE map of the perceived crop (0/1): the lower bound a learned heuristic
# can approach. Costs one Ace.map per planning cycle (~60 ms at 320² on one core).
kind: oracle
crop_size: ${oc.select:dataset.crop_size,320}     # cells; the learned model's crop
resolution: ${oc.select:terrain.resolution,0.05}  # m/cell; must equal ACE's
heading_interpolation: nearest  # nearest channel; linear: between the two nearest channels
