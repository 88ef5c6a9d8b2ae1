# Complex terrain (paper, Sec. V-B: steeper than 15° or rockier than CFA 7 %). Slope and k are
# drawn uniformly over the box below and redrawn until the pair is complex: a mixture of steep
# terrains (15-25°, about half of them) and gentler rock fields (k 7-20 %, Jezero-like).
name: complex
size_m: 40.0          # map side (m): a dataset terrain; use size_m=70 for long drives
resolution: 0.05      # m/cell: the paper's DEM resolution
slope_deg: [0.0, 25.0]  # planar slope (deg); complex past 15°
slope_azimuth_deg: [0.0, 360.0]  # uphill direction, CCW from +x (east); any direction
k: [0.02, 0.20]        # Golombek rock abundance; complex past 7 %; Jezero 15-20 %
terrain_class: complex
fractal:
  enabled: true
  rms_height_m: 0.03  # as benign: the class is slope and rocks (paper)
  hurst: 0.8          # Hurst exponent of Martian topography at metre scales is ≈ 0.7-0.9
  rolloff_wavelength_m: 5.0  # flat spectrum above 5 m, so the map-scale tilt is the plane's
rocks:                # per-rock ranges below are drawn independently for every rock
  enabled: true
  d_min_m: 0.1        # 2 cells across; smaller rocks are map noise to a 0.26 m-radius wheel
  d_max_m: 3.0        # F_k(3 m) < 1e-4 for k <= 0.2: nothing larger matters statistically
  n_bins: 60          # log-spaced diameter bins (in-bin diameter is log-uniform)
  height_ratio: [0.25, 0.5]   # visible height / diameter (Golombek: height ≈ 0.5 D)
  burial_ratio: [0.0, 0.5]    # ellipsoid centre depth / vertical semi-axis: partly buried
  aspect_ratio: [1.0, 1.5]    # footprint elongation, random orientation
craters:
  enabled: true       # degraded small craters, as on the Jezero floor; do not change the class
  density_per_100m2: 0.5      # ≈ 8 craters >= 1 m on a 40 m map
  d_min_m: 1.0        # smaller pits are lost in the fractal relief
  d_max_m: 8.0        # larger craters are map-scale features the planner routes around
  sfd_exponent: 2.0   # cumulative N(>=D) ∝ D^-2: small craters near equilibrium
  depth_ratio: [0.05, 0.15]     # depth / diameter: degraded (fresh ≈ 0.2)
  rim_height_ratio: [0.01, 0.04]  # rim height / diameter (fresh ≈ 0.04, Pike 1977)
