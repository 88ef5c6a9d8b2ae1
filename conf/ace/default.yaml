# ACE (Approximate Clearance Evaluation, Otsu et al. 2020) parameters.
# Wheel footprint: the part of the wheel that can touch the ground, a rectangle of
# wheel_width × contact_length around the contact point, seen at any heading: a disk of radius
# sqrt((w/2)^2 + (l/2)^2). The margin covers the contact point's motion over all suspension
# states (a 20° bogie swing moves the contact ≈ 3 cm) and map registration error.
wheel_contact_length: 0.25   # ±28° of the wheel's lower arc: 2·r·sin(28°)
wheel_margin: 0.04
# The belly pan is split into rectangles no longer than this (5 × 4 for Perseverance's
# 1.6 m × 1.1 m pan); each is covered by a disk through its corners plus belly_margin, and
# clearance is bounded per rectangle (pan low point there minus terrain max in its disk), so a
# slope does not count the uphill edge's terrain against the downhill edge's pan.
belly_sample_spacing: 0.35
belly_margin: 0.02
# Occluded cells (no measurement, but the camera's sight line passed over them) count at that
# sight line's height for every max, and at most this far below the lowest known cell of a
# wheel window for the wheel's min: unseen holes deeper than 10 cm under a wheel are assumed
# absent. The simulator checks every motion on the true terrain, which would expose it.
occluded_hole_depth: 0.10
# ... except where an occluded cell has a seen cell within this many cells (Euclidean): a wheel
# (a 0.263 m-radius, 0.33 m-wide cylinder) resting over it is held by that seen ground, at
# most its sag over the gap below it: 1.4 cm for 1 cell, 3.8 cm for 2 at 0.05 m (a rigorous
# bound, mlnav/ace/ace.py:bridge_sags; gaps wider than half the wheel are never bridged).
# Shadows behind small rocks are slivers of 1-3 cells: without this rule the 10 cm assumption
# failed ~20 % of poses on seen 12° slopes. 0 switches it off.
occluded_bridge_cells: 2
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
