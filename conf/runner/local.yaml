# Local process pool (mlnav/sim/runners.py): one worker per core, each with its own planner
# and ONNX Runtime session (heuristic.threads, 1). workers: 1 runs in this process.
kind: local
workers: 2
threads_per_worker: 1     # OpenCV/OpenMP threads inside a worker
