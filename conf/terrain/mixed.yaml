# Mixed terrain: slope and k drawn independently over both classes' ranges (slopes to 25°,
# rocks to 10 %), for datasets and Monte Carlo runs that report both classes.
# P(benign) = P(slope < 15) * P(k <= 0.07) = 15/25 * 0.05/0.08 = 0.375.
name: mixed
size_m: 40.0          # map side (m): a dataset terrain
resolution: 0.05      # m/cell: the paper's DEM resolution
slope_deg: [0.0, 25.0]  # planar slope (deg); P(< 15°) = 15/25
slope_azimuth_deg: [0.0, 360.0]  # uphill direction, CCW from +x (east); any direction
k: [0.02, 0.10]       # Golombek rock abundance; P(<= 0.07) = 0.05/0.08
terrain_class: null   # either class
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
  enabled: false      # the class is defined by slope and k only; craters would blur it
  density_per_100m2: 0.5
  d_min_m: 1.0
  d_max_m: 8.0
  sfd_exponent: 2.0
  depth_ratio: [0.05, 0.15]
  rim_height_ratio: [0.01, 0.04]
