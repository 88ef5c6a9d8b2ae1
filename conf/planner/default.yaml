# ENav / MLNav path costs (docs/concepts.md; mlnav/planner/costs.py, global_planner.py).
# C_goal is in seconds: "the estimated time to reach the final goal, with an additional
# penalty based on terrain roughness" (MLNav paper §III).
goal_cost:
  traverse_time:
    # Perseverance's top wheel speed on flat ground, 4.2 cm/s (NASA Mars 2020 fact sheet).
    speed_m_s: 0.042
    # Turn in place: the corner wheels, 1.59 m from the turn centre (hypot(1.185, 1.0625),
    # conf/rover/perseverance.yaml), at that wheel speed: 0.042 / 1.59 = 0.0264 rad/s
    # (1.5 °/s; a 90° turn costs 59 s, like 2.5 m of driving).
    turn_rate_rad_s: 0.0264
  roughness:
    # Residual RMS of a least-squares plane over a window_m square of the known map around
    # each pose, averaged over the path's poses, times weight (s per m of RMS): 5 cm RMS
    # (a rock field) costs 25 s, about 0.6 m of driving.
    weight: 500.0
    window_m: 1.0               # about a wheel pair's spacing: wheel-scale rocks, not slopes
    min_known_fraction: 0.5     # fewer known cells in the window: roughness undefined ...
    unknown_roughness_m: 0.03   # ... and the pose counts this (mildly rough; ACE decides)
    resolution_m: 0.1           # fitted on 0.1 m block means: a quarter of the 0.05 m work
  cost_to_go:
    weight: 23.81               # s per m-equivalent = 1 / speed_m_s: a metre ahead costs its drive
  # Dimensionless multipliers per term (ablations: 0 switches a term off).
  weights:
    traverse_time: 1.0
    roughness: 1.0
    cost_to_go: 1.0

# Coarse-grid Dijkstra from the goal (cost-to-go in m-equivalent).
global_planner:
  coarse_resolution: 0.5        # m, rounded to a whole number of map cells (10 at 0.05 m)
  unknown_cost: 1.5             # per m of unknown ground; flat known ground costs 1
  slope_weight: 2.0             # + 2·tan(slope) per m: a 15° block costs 1.54
  roughness_weight: 10.0        # + 10 per m of residual RMS in the 0.5 m block: 5 cm → +0.5
  max_slope_deg: 25.0           # steeper blocks cost max_cost (ACE's pitch/roll limit)
  max_cost: 50.0                # every cell's cost is capped here: high, but never impassable
  off_map_cost: 50.0            # per m beyond the map border (lookups of off-map path ends)
  min_known_fraction: 0.5       # a coarse block is known if half its cells are

# C_total = alpha·C_goal + beta·C_proxy (docs/concepts.md). beta = 0: Baseline ENav (C_goal only).
# beta is in seconds per unit of C_proxy; variants set it (experiment configs).
# proxy neglog: C_proxy = sum of -log(1 - p) over the path's poses (p clipped to 1 - 1e-6),
# -log P(the path passes) if its poses fail independently: one near-certain failure rules the
# path out and weighs accordingly (p = 0.5 adds 0.69 beta, p = 0.99 adds 4.6 beta, a 0/1
# oracle's failing pose 13.8 beta). sum: sum of p, where a sure failure adds only beta.
alpha: 1.0
beta: 0.0
proxy: neglog
