# DT: the default tree plus a third layer of 11 arcs of 3 m (paper §V-C: "adding a set of 11
# arcs to previous leaf nodes, extending the planning horizon to 9m"; docs/concepts.md):
# 14 turns · 11 · 11 · 11 = 18,634 paths, 9 m ahead (36 poses along the arcs).
# Turn check, pose spacing and radius as in default.yaml (see its comments for each choice).
name: dt
n_turns: 14
max_turn_deg: 180.0
turn_check_step_deg: 9.0
pose_spacing: 0.25
min_turn_radius: 3.0
layers:
  - {arc_length: 3.0, n_curvatures: 11}
  - {arc_length: 3.0, n_curvatures: 11}
  - {arc_length: 3.0, n_curvatures: 11}
