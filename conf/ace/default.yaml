# ACE (Approximate Clearance Evaluation, Otsu et al. 2020) parameters: mlnav/ace/footprint.py
# (the rigid-wheel rest and its margins), mlnav/ace/ace.py (the bounds). Metres; keys ending
# _deg are degrees.
#
# Each wheel is a rigid cylinder (conf/rover: radius, width) resting on the highest point of
# its own profile. A wheel's height interval covers only what is truly uncertain: where the
# wheel is (the two margins below), how it is turned (the heading margin), the map's noise and
# its unknown cells.

# Half the spacing at which the planner verifies the motion it executes (5 cm and 2°:
# mlnav/planner/planner.py, EXECUTION_CHECK_STEP_M): every pose the rover drives through lies
# within this of a verified pose.
sweep_margin: 0.025
# Execution error: slip and localization move the wheels from where the plan put them. Must
# cover mlnav/sim/slip.py's bound for conf/sim/default.yaml (tests/sim/test_slip.py). ENav
# answers slip the same way: it enlarges the wheel windows.
pose_margin: 0.04
# The footprint may be turned by this about its wheel centre: half the 2° verification step
# plus the slip model's heading error.
heading_margin_deg: 2.0
# Map noise: heights are bounded at ± this many σ of the map's per-cell height σ (the
# perception model's stereo noise, fused over views: the map's "variance" layer). 0 trusts the
# map as exact; a map without the layer (the truth) has σ = 0.
noise_sigmas: 3.0
# Lower bounds take the least rest over a lattice of wheel-centre places every this many cells:
# 1 = every cell (tightest: a 0.035 m covering radius at 0.05 m/cell); 2 halves the work.
lower_sample_cells: 1
# The belly pan is split into rectangles no longer than this (5 × 4 for Perseverance's
# 1.6 m × 1.1 m pan); clearance is bounded per rectangle (pan low point there minus terrain max
# in its window), so a slope does not count the uphill edge's terrain against the downhill
# edge's pan.
belly_sample_spacing: 0.35
# Cost of a passing pose: sum of weight · (bound / limit)^2 over the checked quantities,
# so the cost grows smoothly as a pose approaches any limit (0 on flat ground, except
# clearance whose usage is relative to its flat-ground value).
cost_weights:
  roll: 1.0
  pitch: 1.0
  tilt: 1.0
  rocker: 0.5
  bogie: 0.5
  clearance: 1.0
