# Perseverance (Mars 2020) mobility model. Geometry: JPL's public m2020-urdf-models,
# rover/m2020.urdf (docs/concepts.md). Body frame: x forward, y left, z up, origin on the ground
# under the middle axle. Lengths in metres; keys ending _deg are degrees.
name: perseverance

wheel_radius: 0.263
wheel_width: 0.33
# Wheel centres in the body frame (x, y); all at z = wheel_radius on flat ground.
wheels:
  front: [1.185, 1.0625]
  middle: [0.0, 1.1845]
  rear: [-1.075, 1.0625]
# Differential (rocker) pivot and bogie pivot (x, |y|, z).
diff_pivot: [0.304, 0.7996, 0.893]
bogie_pivot: [-0.450, 0.920, 0.663]

# Belly pan: a rectangle under the body (our choice: it spans the chassis box between the
# wheel pairs, inside the wheels' inner edges at |y| ≈ 0.90 m). Lowest chassis point
# 0.60 m over flat ground (published figures: 0.56-0.6 m).
belly:
  x_range: [-0.70, 0.90]
  half_width: 0.55
  height: 0.60

# ACE limits. Sources: Curiosity's public flight limits (pitch/roll ±15°, tilt 30°, bogie 17°,
# differential 7°); ENav's first tilt limit on Mars was 16°. Pitch and roll are allowed up to
# 25°, between the ±15° attitude limit and the 30° tilt limit, so that the paper's complex
# slopes (15-25°) are drivable where the rocks allow. The bogie limit is Curiosity's 17° widened
# to 20°: ACE's bogie bound carries the spread of the middle and rear wheels' height intervals
# on slopes (benchmarks/bench_ace_tightness.py), and at 17° the planner is boxed in on complex
# terrain that it drives at 20°; the rocker limit is Curiosity's.
limits:
  roll_deg: 25.0        # between Curiosity's ±15° attitude limit and its 30° tilt limit
  pitch_deg: 25.0
  tilt_deg: 30.0        # Curiosity's tilt limit
  rocker_deg: 7.0       # Curiosity's differential limit
  bogie_deg: 20.0       # Curiosity's 17°, widened (above)
  min_clearance: 0.20   # belly pan over terrain (m): rocks up to ~0.4 m pass on flat ground
  max_wheel_drop: null  # optional (m): z+ - z- within one wheel box; null = not checked

# Lever that turns the left-right difference of the side-view pivot heights into roll:
# wheel_plane (lateral position of the wheels' plane, ≈ 1.10 m: a side slope α reads roll ≈ α)
# or diff_pivot (the differential pivots' track, 2 × 0.7996 m, which reads 1.38 α). See
# mlnav/ace/kinematics.py:roll_separation.
roll_lever: wheel_plane
