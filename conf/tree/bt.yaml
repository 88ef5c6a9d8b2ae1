# BT: the default tree with the branching raised by 4 at each depth (paper §V-C, "Performance
# vs. Tree Design"; docs/concepts.md): 18 turns · 15 arcs of 3 m · 15 arcs of 3 m = 4,050 paths.
# Turn check, pose spacing and radius as in default.yaml (see its comments for each choice).
name: bt
n_turns: 18               # every 20° over the full circle: 0, ±20°, ..., ±160°, +180°
max_turn_deg: 180.0
turn_check_step_deg: 9.0
pose_spacing: 0.25
min_turn_radius: 3.0      # 15 curvatures in [-1/3, 1/3] m⁻¹: finer steps, same extremes
layers:
  - {arc_length: 3.0, n_curvatures: 15}
  - {arc_length: 3.0, n_curvatures: 15}
