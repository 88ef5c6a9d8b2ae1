"""The benchmarks' figures into docs: reports/bench/*.json (written by `make bench`) rendered
as reports/benchmarks.md and published into the `benchmarks` block of docs/benchmarks.md.

python -m pipelines.publish_benchmarks [--bench-dir reports/bench] [--doc docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mlnav.cli import run_stage


def publish_benchmarks(bench_dir: Path, out: Path, doc: Path) -> None:
    from mlnav.io import write_atomic
    from mlnav.report.benchmarks import render_benchmarks
    from mlnav.report.publish import publish

    text = render_benchmarks(bench_dir)
    write_atomic(out, text + "\n")
    print(f"written: {out}")
    if not doc.is_file():
        print(f"{doc}: not found, nothing published")
        return
    done = publish(doc, {"benchmarks": text})
    print(f"{doc}: {'benchmarks block published' if done else 'no benchmarks block'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench-dir", type=Path, default=Path("reports/bench"))
    ap.add_argument("--out", type=Path, default=Path("reports/benchmarks.md"))
    ap.add_argument("--doc", type=Path, default=Path("docs/benchmarks.md"))
    args = ap.parse_args()
    run_stage(lambda: publish_benchmarks(args.bench_dir, args.out, args.doc))


if __name__ == "__main__":
    main()
