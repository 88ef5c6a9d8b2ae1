# Rover perception (mlnav/perception, docs/concepts.md): which truth cells the mast cameras see
# from one pose, and how noisy their heights are. Metres unless the key ends in _deg.
_target_: mlnav.perception.PerceptionConfig

# Perseverance's Navcams sit ~2 m above the ground on the Remote Sensing Mast.
mast_height: 2.0
# Horizontal range limits, measured to cell centres. The nearest metre is hidden by the
# rover's own deck and wheels; 10 m covers ENav's ~6 m path tree with margin.
min_range: 1.0
max_range: 10.0
# ENav takes a navcam panorama before planning: 360. A smaller value keeps a wedge of that
# width centred on the heading.
fov_deg: 360.0
# Stereo height noise, zero mean, independent per cell: sigma(d) = noise_sigma0 +
# noise_sigma_per_m2 * d^2 (0.4 cm at 2 m, 0.6 cm at 5 m, 1.3 cm at 10 m). From the stereo
# range error sigma_r = d^2 * IFOV * sigma_disp / baseline (Perseverance Navcam: IFOV 0.33
# mrad/px, baseline 0.424 m, Maki et al. 2020; sigma_disp 0.25 px): 0.5 cm at 5 m, 2 cm at
# 10 m of range, of which the height sees sin(depression) = 0.2-0.4, i.e. 2-4 mm. The model
# is 2-3x that, for texture-poor ground and calibration; the map fuses views by inverse
# variance (mlnav.perception.fusion). Set both to 0 for exact heights.
noise_sigma0: 0.003
noise_sigma_per_m2: 0.0001
# A cell counts as seen if the sight line to a point this far above its surface is clear:
# terrain grazed to within 1 cm is seen (stereo's own error is 0.3-1.3 cm). The viewshed itself
# needs no slack: planes are fully seen with 0.
occlusion_tolerance: 0.01
# Occluded cells (in range and FOV, hidden behind nearer terrain) get a "ceiling" layer: an
# upper bound on their height, z_cam + d * horizon_slope + ceiling_margin, from the sight line
# that passed over them (had they been higher, the camera would have seen them). The simulator
# draws that line over the true occluder, so the bound holds with 0; the margin stands for
# what a rover could not know: its stereo measurement of the occluder's tip (sigma ~1 cm at
# 4-5 m, ~3 sigma at mid range = 3 cm) and the polar discretization of the horizon.
ceiling_margin: 0.03
