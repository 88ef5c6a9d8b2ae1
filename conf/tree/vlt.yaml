# VLT: variable-length arcs (paper §V-C; docs/concepts.md): 11 turns in place, then 15 arcs of 1 m,
# 11 arcs of 2 m and 7 arcs of 3 m → 11·15·11·7 = 12,705 paths, 6 m ahead (24 poses along
# the arcs, as in the default tree).
# Turn check, pose spacing and radius as in default.yaml (see its comments for each choice).
name: vlt
n_turns: 11               # every 32.7° over the full circle: 0, ±32.7°, ..., ±163.6° (no 180°)
max_turn_deg: 180.0
turn_check_step_deg: 9.0
pose_spacing: 0.25
min_turn_radius: 3.0      # one radius for all depths: a 1 m arc turns ≤ 19°, a 3 m arc ≤ 57°
layers:
  - {arc_length: 1.0, n_curvatures: 15}
  - {arc_length: 2.0, n_curvatures: 11}
  - {arc_length: 3.0, n_curvatures: 7}
