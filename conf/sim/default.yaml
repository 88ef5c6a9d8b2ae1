# The closed-loop simulator (mlnav/sim/closed_loop.py: SimParams). Lengths in metres;
# keys ending _deg are degrees. Evaluate and drive take it as `sim`: override with sim.KEY=...
goal_radius_m: 1.0
execute_m: 1.0            # driven per cycle after the turn (ENav: ~1 m, then replan)
max_cycles: 150           # 1 m per cycle: 2.5 x the longest (60 m) drive
max_distance_factor: 3.0  # timeout once driven > factor x straight-line distance
max_stuck_cycles: 5       # consecutive cycles without a passing path
approach_view_m: 2.0      # the start's ground is seen from this far back along the approach

# Imperfect execution (mlnav/sim/slip.py: SlipParams). Each cycle the rover plans from a pose
# estimate, then executes the planned motion from its true pose, perturbed by the ground.
# Every random part is uniform and every term clipped: their worst case over one cycle,
# SlipModel.wheel_displacement_bound, is what ACE's pose_margin and heading_margin_deg must
# cover (tests/sim/test_slip.py) for a 180° turn and an execute_m drive.
# enabled: false executes exactly as planned from the true pose (no localization error either).
slip:
  enabled: true
  # Along-track slip s (the rover covers (1 - s) of each planned step) = gain x uphill slope
  # along the direction of travel (plane fit of the true terrain at the wheel centres)
  # + U(-noise, noise) per motion, clipped to [0, max]. Assumption, in the range of the
  # published MER/MSL figures: 1 % per degree, 10 % at 10°, 20 % at 20° on firm ground. MER
  # visual odometry measured slip up to 125 % on slopes up to 31° in loose material (Maimone,
  # Cheng & Matthies, JFR 2007); Opportunity saw up to 50 % slip in Endurance crater (NASA
  # PIA06835); Curiosity up to 77 % on megaripples (Arvidson et al., JFR 2016). The cap 0.5 is
  # about where flight drives stop on a slip check (Maimone et al. 2007) rather than go on.
  along_per_slope_deg: 0.01
  along_noise: 0.02
  along_max: 0.5
  # Downhill drift per executed metre = gain x side slope, capped. Assumption: firm ground with
  # visual odometry closing the path (Helmick et al. 2006, slip-compensated path following),
  # 0.8 cm per metre at 16° and above; sand side slopes drift far more and are out of scope.
  lateral_per_slope_deg: 0.0005
  lateral_max: 0.008
  # Heading rate error, U(-x, x) degrees per executed metre, drawn per motion. Assumption: the
  # IMU-propagated heading of MER/MSL/Perseverance drifts well under 1° per metre; 0.2°/m.
  heading_per_m_deg: 0.2
  # Turn in place: error U(-x, x) times the turn angle (0.18° on a 180° turn). Assumption: the
  # IMU closes turns in place on heading; 0.1 %.
  turn_error_frac: 0.001
  # Localization: the estimate lies uniformly within loc_xy_m of the true position and
  # ± loc_heading_deg of its heading, redrawn each cycle (visual odometry re-anchors the pose
  # every step; MER's resolved motions as small as 2 mm, Maimone et al. 2007). Assumption:
  # 1 cm and 0.1° over a 1 m cycle.
  loc_xy_m: 0.01
  loc_heading_deg: 0.1
