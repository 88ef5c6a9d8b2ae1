"""Learned-heuristic latency per planning cycle: ONNX Runtime at 1 and 2 threads beside torch
eager at 1 thread, each architecture at its conf/model defaults, deployment size 320².

    python benchmarks/bench_heuristic.py [--json reports/bench_heuristic.json] [--runs 30]
                                         [--models unet,pspnet] [--set 'widths=[8,16,32,64,128]']
                                         [--profile] [--onnx models/heuristic.onnx ...]

One call = what the planner pays once per cycle: normalize a (320, 320) relative-height crop,
run the network, get (8, 320, 320) logits. Weights are random (latency does not depend on
them; a refiner's work depends on the terrain, so the latency target, ≤ 25 ms median
single-thread, is the planning cycle's: bench_cycle.py). Size target: ≤ 13 MB. ``--profile``
adds, per model, ONNX Runtime's own per-operator kernel times at 1 thread (its profiler adds
some overhead: the shares, not the sums, are the figure to read). ``--onnx FILE`` (repeatable)
times exported files instead, through the planner's loader at the file's own crop size: the
artifact a planner would deploy, measured on the machine it runs on (rows named by the file;
no torch column; only the architectures named by ``--models``, if given, beside them).
``--dataset DIR`` times the files on ``--val-crops`` validation crops of that dataset (heights
and ceilings, spread over the split, taken in turn) in place of one random crop: a refined
U-Net's cost (``pipelines.refine``) grows with the share of poses it decides, which depends
on the terrain.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SIZE = 320  # cells: conf/dataset crop_size at 0.05 m/cell
RESOLUTION = 0.05
TARGET_MS, TARGET_MB = 25.0, 13.0  # deployed U-Net, single-thread median
ALL_MODELS = "unet,segnet,deeplabv3plus,pspnet"


def model_config(name: str) -> dict:
    """kwargs of conf/model/<name>.yaml, or {} (factory defaults) if the file is absent."""
    from omegaconf import OmegaConf

    path = ROOT / "conf" / "model" / f"{name}.yaml"
    if not path.is_file():
        return {}
    cfg = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    return dict(cfg.get("kwargs") or {})


def latencies_ms(fn, runs: int, warmup: int = 5) -> np.ndarray:
    """Wall time (ms) of ``runs`` calls of ``fn`` after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    out = np.empty(runs)
    for i in range(runs):
        t0 = time.perf_counter()
        fn()
        out[i] = (time.perf_counter() - t0) * 1e3
    return out


def op_profile(path: Path, x: np.ndarray, runs: int) -> list[tuple[str, float]]:
    """(ONNX op type, kernel ms per call) at 1 thread, most expensive first, from ORT's
    profiler over ``runs`` calls of the network on input ``x`` (1, 3, S, S)."""
    import json
    from collections import Counter

    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = so.inter_op_num_threads = 1
    so.enable_profiling = True
    so.profile_file_prefix = str(path.with_suffix(""))
    session = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    feed = {session.get_inputs()[0].name: x}
    for _ in range(5):
        session.run(None, feed)
    trace = Path(session.end_profiling())  # the warm-up calls' trace: discarded
    trace.unlink()
    session = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    for _ in range(runs):
        session.run(None, feed)
    trace = Path(session.end_profiling())
    events = json.loads(trace.read_text())
    trace.unlink()
    us: Counter[str] = Counter()
    for e in events:
        if e.get("cat") == "Node" and e.get("name", "").endswith("_kernel_time"):
            us[e["args"]["op_name"]] += e["dur"]
    return [(op, t / runs / 1e3) for op, t in us.most_common()]


def random_crop(size: int) -> np.ndarray:
    """(size, size) float32 relative heights with 20 % unknown cells, as in a perceived map."""
    rng = np.random.default_rng(0)
    height = rng.normal(0.0, 0.3, (size, size)).astype(np.float32)
    height[rng.random(height.shape) < 0.2] = np.nan
    return height


def bench_model(
    name: str, runs: int, workdir: Path, overrides: dict | None = None, profile: bool = False
) -> dict:
    import torch

    from mlnav.heuristic_contract import HeuristicMetadata
    from mlnav.models.export import check_parity, export_onnx
    from mlnav.models.factory import build_model
    from mlnav.planner.heuristic_onnx import OnnxHeuristic

    torch.manual_seed(0)
    kwargs = {**model_config(name), **(overrides or {})}
    model = build_model(name, **kwargs).eval()
    meta = HeuristicMetadata(resolution=RESOLUTION, crop_size=SIZE, model=name)
    path = export_onnx(model, workdir / f"{name}.onnx", input_size=SIZE, metadata=meta)

    height = random_crop(SIZE)
    x = meta.normalization.apply(height)[None]  # what predict_logits feeds the network
    parity = check_parity(model, path, x)

    ort_ms = {}
    for threads in (1, 2):
        heuristic = OnnxHeuristic(path, threads=threads, expected_crop_size=SIZE)
        ort_ms[threads] = latencies_ms(lambda h=heuristic: h.predict_logits(height), runs)

    def torch_call() -> np.ndarray:
        with torch.inference_mode():
            return model(torch.from_numpy(meta.normalization.apply(height)[None])).numpy()

    torch_ms = latencies_ms(torch_call, runs)
    return {
        "ops": op_profile(path, x, runs) if profile else [],
        "ort1": ort_ms[1],
        "ort2": ort_ms[2],
        "torch1": torch_ms,
        "onnx_mb": path.stat().st_size / 1e6,
        "params": sum(p.numel() for p in model.parameters()),
        "parity": parity,
    }


def bench_file(path: Path, runs: int, crops: list | None = None, profile: bool = False) -> dict:
    """``bench_model``'s figures for an exported file: ORT at 1 and 2 threads through the
    planner's loader, on a random crop of the file's own size, or taking ``crops`` ((height,
    ceiling) pairs) in turn; ``profile``: ORT's per-operator times on the first of them. No
    torch model lies beside it: its torch, parity and params figures are None."""
    from itertools import cycle

    from mlnav.planner.heuristic_onnx import OnnxHeuristic

    metadata = OnnxHeuristic(path, threads=1).metadata
    size = metadata.crop_size
    inputs = crops or [(random_crop(size), None)]
    ort_ms = {}
    for threads in (1, 2):
        heuristic = OnnxHeuristic(path, threads=threads)
        turn = cycle(inputs)
        ort_ms[threads] = latencies_ms(lambda h=heuristic, t=turn: h.predict_logits(*next(t)), runs)
    first = metadata.normalization.apply(*inputs[0])[None]
    return {
        "ops": op_profile(path, first, runs) if profile else [],
        "ort1": ort_ms[1],
        "ort2": ort_ms[2],
        "torch1": None,
        "onnx_mb": path.stat().st_size / 1e6,
        "params": None,
        "parity": None,
        "size": size,
    }


def onnx_labels(paths: list[Path], taken: list[str]) -> list[tuple[str, Path]]:
    """A row name and JSON key prefix per ``--onnx`` file: its stem, or its path without the
    suffix where two files share a stem or a stem is a benchmarked model's name."""
    stems = [p.stem for p in paths]
    return [
        (p.stem if stems.count(p.stem) == 1 and p.stem not in taken else str(p.with_suffix("")), p)
        for p in paths
    ]


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=30, help="timed calls per setting (≥ 20)")
    ap.add_argument(
        "--models", default=None, help="comma list (default: all four; none with --onnx)"
    )
    ap.add_argument(
        "--onnx",
        action="append",
        default=[],
        type=Path,
        metavar="FILE",
        help="time this exported heuristic (repeatable)",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a model kwarg of conf/model/<name>.yaml (repeatable)",
    )
    ap.add_argument(
        "--profile", action="store_true", help="also print ORT's kernel time per operator type"
    )
    ap.add_argument(
        "--dataset", type=Path, default=None, help="time --onnx files on its validation crops"
    )
    ap.add_argument("--val-crops", type=int, default=16, help="crops of --dataset (default 16)")
    args = ap.parse_args()
    if args.runs < 20:
        ap.error("--runs must be ≥ 20 for a meaningful p95")
    bad = [item for item in args.set if "=" not in item or item.startswith("=")]
    if bad:
        ap.error(f"--set {bad[0]!r}: expected KEY=VALUE, e.g. --set 'widths=[8,16,32,64,128]'")
    missing = [str(p) for p in args.onnx if not p.is_file()]
    if missing:
        ap.error(f"--onnx {missing[0]}: no such file; export one with pipelines.export")
    if args.dataset is not None and not (args.dataset / "val").is_dir():
        ap.error(f"--dataset {args.dataset}: no val/ split; make one with pipelines.make_dataset")
    if args.dataset is not None and args.val_crops < 1:
        ap.error("--val-crops must be ≥ 1")
    from omegaconf import OmegaConf

    from mlnav.data.datamodule import spread_val_crops

    # The dotlist parser of the configs: values typed as in a Hydra override (16 → int).
    overrides = OmegaConf.to_container(OmegaConf.from_dotlist(args.set))
    import torch

    torch.set_num_threads(1)  # the torch column is single-thread, and so is the export
    models = args.models if args.models is not None else "" if args.onnx else ALL_MODELS
    names = [n.strip() for n in models.split(",") if n.strip()]
    rows, figures = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        results = [(n, bench_model(n, args.runs, work, overrides, args.profile)) for n in names]
        crops = None if args.dataset is None else spread_val_crops(args.dataset, args.val_crops)
        labels = onnx_labels(args.onnx, names)
        results += [(lb, bench_file(p, args.runs, crops, args.profile)) for lb, p in labels]
    for name, r in results:
        med = {k: float(np.median(r[k])) for k in ("ort1", "ort2")}
        p95 = {k: float(np.percentile(r[k], 95)) for k in ("ort1", "ort2")}
        torch1 = None if r["torch1"] is None else float(np.median(r["torch1"]))
        rows.append(
            [
                name,
                "-" if r["params"] is None else f"{r['params'] / 1e6:.2f} M",
                f"{r['onnx_mb']:.2f}",
                med["ort1"],
                p95["ort1"],
                med["ort2"],
                p95["ort2"],
                "-" if torch1 is None else torch1,
                "-" if r["parity"] is None else f"{r['parity']:.1e}",
            ]
        )
        row = {
            "ort1_ms": med["ort1"],
            "ort1_p95_ms": p95["ort1"],
            "ort2_ms": med["ort2"],
            "ort2_p95_ms": p95["ort2"],
            "torch1_ms": torch1,
            "onnx_mb": r["onnx_mb"],
            "params": r["params"],
            "parity": r["parity"],
            "crop_size": r.get("size", SIZE),
        }
        figures |= {f"{name}_{k}": v for k, v in row.items() if v is not None}
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    print_table(
        f"Learned heuristic per call at {SIZE}², {args.runs} runs (ms; target unet ≤ "
        f"{TARGET_MS:g} ms ORT 1 thread, ≤ {TARGET_MB:g} MB; load average {load})",
        ["model", "params", "MB", "ort1 med", "ort1 p95", "ort2 med", "ort2 p95", "torch1 med",
         "parity"],
        rows,
    )  # fmt: skip
    for name, r in results:
        if r["ops"]:
            total = sum(ms for _, ms in r["ops"])
            print_table(
                f"{name}: ORT kernel time per operator type, 1 thread (ms per call, profiler on)",
                ["op", "ms", "share %"],
                [[op, ms, 100.0 * ms / total] for op, ms in r["ops"]] + [["total", total, 100.0]],
            )
            figures[f"{name}_ops_ms"] = dict(r["ops"])
    if "unet_ort1_ms" in figures:
        ok = figures["unet_ort1_ms"] <= TARGET_MS and figures["unet_onnx_mb"] <= TARGET_MB
        print(f"deployed U-Net target {'met' if ok else 'NOT met'}")
    for label, path in labels:
        ok = figures[f"{label}_ort1_ms"] <= TARGET_MS and figures[f"{label}_onnx_mb"] <= TARGET_MB
        print(f"{path}: deployment target {'met' if ok else 'NOT met'}")
    write_json(args.json, {**figures, "size": SIZE, "runs": args.runs})


if __name__ == "__main__":
    main()
