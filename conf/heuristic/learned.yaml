# MLNav: the exported CNN (ONNX, pipelines.export), one inference per planning cycle on the
# rover-centric crop. The loader refuses a model made for another resolution or crop size.
kind: learned
# auto: this checkout's trained model (models/heuristic.onnx) when there is one, else the
# shipped pretrained/heuristic.onnx; or the path of any ONNX file from pipelines.export.
model_path: auto
threads: 1                      # ONNX Runtime intra-op threads (taken from ACE and the search)
crop_size: ${oc.select:dataset.crop_size,320}
# The map the planner sees: the terrain resolution (a DEM: its target resolution).
resolution: ${oc.select:terrain.target_resolution,${oc.select:terrain.resolution,0.05}}
heading_interpolation: nearest  # nearest channel; linear: between the two nearest
# Input heights are relative to the ground under the rover: the median of the known cells
# within this radius of the rover (its own footprint is often unseen).
reference_radius_m: 1.5
