"""Shared benchmark plumbing: a printed table and an optional --json file of the figures.

The JSON file holds the figures, the machine, the benchmark's one-line description and the
tables it printed, so ``python -m pipelines.publish_benchmarks`` can show them as they were
printed (``make bench`` runs it after the benchmarks).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path

# What this run printed, for write_json: the description and every table.
_PRINTED: dict = {"description": "", "tables": []}


def parser(description: str) -> argparse.ArgumentParser:
    _PRINTED["description"] = description
    _PRINTED["tables"] = []
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    return ap


def best_of(fn: Callable[[], object], repeats: int = 5, min_time: float = 0.2) -> float:
    """Best wall time (s) of ``fn`` over ``repeats`` runs, each repeated to last ``min_time``."""
    best = float("inf")
    for _ in range(repeats):
        n, t0 = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            dt = time.perf_counter() - t0
            if dt >= min_time:
                break
        best = min(best, dt / n)
    return best


def machine() -> str:
    """The CPU (model, vector ISA, count) and Python a table's figures were measured with."""
    from mlnav.hardware import describe_cpu

    return f"{describe_cpu()}, Python {platform.python_version()}"


def print_table(title: str, header: list[str], rows: list[list[object]]) -> None:
    cells = [header] + [[f"{c:,.1f}" if isinstance(c, float) else str(c) for c in r] for r in rows]
    _PRINTED["tables"].append({"title": title, "header": cells[0], "rows": cells[1:]})
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    print(f"\n{title}  ({machine()})")
    for i, r in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)))
        if i == 0:
            print("  ".join("-" * w for w in widths))


def write_json(path: Path | None, figures: dict) -> None:
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    printed = {"description": _PRINTED["description"], "tables": _PRINTED["tables"]}
    tmp.write_text(json.dumps({**figures, "machine": machine(), "printed": printed}, indent=2))
    tmp.replace(path)
