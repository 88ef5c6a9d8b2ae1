# ENav's default tree of paths (paper §V-C): 14 turns in place, then 11 arcs of 3 m,
# then 11 more arcs of 3 m → 14·11·11 = 1,694 paths, ≈ 6 m ahead. The rover cannot steer
# while driving, so every arc has one fixed curvature. Built by mlnav/planner/tree.py.
# Lengths in metres; keys ending _deg are degrees.
name: default

# Turn in place to one of n_turns relative headings. max_turn_deg: 180 spreads them evenly
# over the full circle, k·360°/n wrapped to (-180°, 180°] (14 turns: 0, ±25.7°, ..., ±154.3°,
# +180°): symmetric, straight ahead included, and a goal behind the rover reachable in one
# cycle. With max_turn_deg < 180 they are linspace(-max, max, n) and n must be odd.
n_turns: 14
max_turn_deg: 180.0

# A turn is checked by ACE poses at the start position every ≤ 9° of heading along the turn
# (end heading included, current pose not): the footprint sweeps while turning, and 9° moves
# the front wheel centres (≈ 1.59 m from the centre) ≈ 0.25 m, the spacing along arcs.
turn_check_step_deg: 9.0

# ACE every 0.25 m along the arcs (24 poses for 6 m); each arc's end pose included.
pose_spacing: 0.25

# Curvatures of a layer: n_curvatures (odd, 0 = straight included) evenly spaced in
# [-1/R, +1/R]. Our choice: R = 3 m, so a 3 m arc turns up to 57° and one curvature step
# (1/15 m⁻¹) turns a 3 m arc by 11.5°. A layer may override it with its own min_turn_radius.
min_turn_radius: 3.0

layers:
  - {arc_length: 3.0, n_curvatures: 11}
  - {arc_length: 3.0, n_curvatures: 11}
