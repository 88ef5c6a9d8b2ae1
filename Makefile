# MLNav: `make demo` runs the whole pipeline at demo scale; `make test` runs the tests.
# Both create .venv with Python 3.11 and install everything on a fresh machine.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv demo full release test test-slow lint bench report-screenshot clean-data

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "need $(PYTHON) on PATH (or make PYTHON=python3)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first, as a matching pair: segmentation-models-pytorch needs torchvision (through
	# timm), and a torchvision imports only beside the torch it was built for. The package's
	# `torch>=2.4` is then satisfied and pip fetches nothing bigger. pip takes the pair from its
	# configured sources (PIP_INDEX_URL, PIP_FIND_LINKS): a CPU-only index keeps the venv small.
	$(PY) -m pip install --quiet torch==2.14.1 torchvision==0.29.1
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	# The DVC pipeline (dvc.yaml) at the scale in params.yaml (demo): dataset, four networks,
	# Table II, ONNX export, the four planner variants the targets compare in Monte Carlo
	# (synthetic and real terrain), report. Reruns only what changed; a killed run resumes.
	# The stages call `python`: the venv goes first on PATH.
	PATH="$(abspath $(VENV))/bin:$$PATH" $(VENV)/bin/dvc repro
	@echo "report: $(abspath reports/index.html)  (Table I, Table II, drive pictures)"

# The shipped heuristic's recipe (docs/reproduction.md): scale=full, every variant of Table I
# and Table III on 30 test terrains per class; hours on 2 cores. Its own clone: the outputs go
# to the demo's paths. The parameters are set in params.yaml and `dvc repro` runs them, so a
# killed run resumes with `make full` (`dvc exp run` would delete an unfinished stage's
# outputs). Then `make release` ships its heuristic.
FULL_PARAMS := scale=full \
	'variants_classic=[baseline,baseline_dagger,oracle_dagger,sobel_dagger,oracle_dagger_ff]' \
	'variants_learned=[mlnav,mlnav_dagger,mlnav_dagger_bt,mlnav_dagger_dt,mlnav_dagger_vlt,mlnav_dagger_ff]' \
	'variants_real_classic=[baseline,baseline_dagger,oracle_dagger]'
full: $(STAMP)
	$(PY) -m pipelines.set_params $(FULL_PARAMS)
	PATH="$(abspath $(VENV))/bin:$$PATH" $(VENV)/bin/dvc repro
	@echo "report: $(abspath reports/index.html); ship its heuristic: make release"

# pretrained/ from the finished `make full` (pipelines.release: the ONNX file, its model
# card and metrics.json); commit them.
release: $(STAMP)
	$(PY) -m pipelines.release scale=full 'command="make full"'

# The fast suite; `make test-slow` runs the few long end-to-end tests (marked slow: the DVC
# pipeline at scale=test, the Ray backend), one test file per process so module fixtures run
# once. CI (.ci/run) runs test, test-slow and lint.
test: $(STAMP)
	HF_HUB_OFFLINE=1 $(VENV)/bin/pytest -q -n 2 -m "not slow"

test-slow: $(STAMP)
	HF_HUB_OFFLINE=1 $(VENV)/bin/pytest -q -n 2 --dist loadfile -m slow

lint: $(STAMP)
	$(VENV)/bin/ruff check mlnav pipelines benchmarks tests
	# The layering of mlnav (pyproject.toml's [tool.importlinter] contracts).
	$(VENV)/bin/lint-imports --no-logo

# Every benchmark prints its table and writes its figures to reports/bench/<name>.json;
# publish_benchmarks renders them into reports/benchmarks.md and docs/benchmarks.md's block.
BENCH_OUT := reports/bench
bench: $(STAMP)
	$(PY) benchmarks/bench_ace.py --json $(BENCH_OUT)/bench_ace.json
	$(PY) benchmarks/bench_dataset.py --json $(BENCH_OUT)/bench_dataset.json
	$(PY) benchmarks/bench_heuristic.py --json $(BENCH_OUT)/bench_heuristic.json
	$(PY) benchmarks/bench_planner.py --json $(BENCH_OUT)/bench_planner.json
	$(PY) benchmarks/bench_cycle.py --json $(BENCH_OUT)/bench_cycle.json
	$(PY) benchmarks/bench_ace_tightness.py --json $(BENCH_OUT)/bench_ace_tightness.json
	$(PY) benchmarks/bench_ace_perceived.py --json $(BENCH_OUT)/bench_ace_perceived.json
	$(PY) benchmarks/bench_montecarlo.py --json $(BENCH_OUT)/bench_montecarlo.json
	# needs data/dataset (dvc repro dataset)
	$(PY) benchmarks/bench_label_information.py --json $(BENCH_OUT)/bench_label_information.json
	$(PY) benchmarks/bench_training.py --json $(BENCH_OUT)/bench_training.json
	# the planner's heuristic file: models/heuristic.onnx (dvc repro export), else pretrained/
	$(PY) benchmarks/bench_pose_order.py --json $(BENCH_OUT)/bench_pose_order.json
	# reads the outputs of the last dvc repro
	$(PY) benchmarks/bench_pipeline.py --json $(BENCH_OUT)/bench_pipeline.json
	$(PY) -m pipelines.publish_benchmarks --bench-dir $(BENCH_OUT)

# The HTML report as a 1400 px browser window shows it, as reports/index.png (Debian:
# apt-get install chromium); tests/report/test_document.py checks the same width.
report-screenshot:
	chromium --headless --no-sandbox --disable-gpu --hide-scrollbars --window-size=1400,2000 \
	  --screenshot=$(abspath reports/index.png) file://$(abspath reports/index.html)

clean-data:
	rm -rf data/dataset models reports
