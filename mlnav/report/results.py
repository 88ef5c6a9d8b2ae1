"""The evaluation report: paper Table I from every variant's Monte Carlo run, the targets the
project set, Table II (heuristic models), bar plots and example drives.

Inputs: ``<eval_dir>/<variant>/aggregate.json`` and ``trials.csv`` (written by
:func:`mlnav.sim.montecarlo.evaluate`) and ``models.md`` (:mod:`mlnav.models.compare`).
Outputs, in ``out_dir``: ``results.md`` (pictures beside it in ``figures/``) and a
self-contained ``index.html`` (pictures embedded as base64 PNG, no external links), each
written to a temporary file and renamed.

Both files are rendered from one list of blocks (heading, paragraph, list, table, image), so
the markdown and the HTML page always say the same thing.
"""

from __future__ import annotations

import base64
import datetime as dt
import html
import json
import math
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mlnav.io import write_atomic

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"

# The paper's Table I columns, in its order, then the ablations the project adds.
PAPER_VARIANTS = (
    "baseline",
    "mlnav",
    "baseline_dagger",
    "mlnav_dagger",
    "mlnav_dagger_bt",
    "mlnav_dagger_dt",
    "mlnav_dagger_vlt",
    "oracle_dagger",
    "sobel_dagger",
    "mlnav_dagger_ff",
    "oracle_dagger_ff",
)
VARIANT_LABELS = {
    "baseline": "Baseline",
    "mlnav": "MLNav",
    "baseline_dagger": "Baseline†",
    "mlnav_dagger": "MLNav†",
    "mlnav_dagger_bt": "BT",
    "mlnav_dagger_dt": "DT",
    "mlnav_dagger_vlt": "VLT",
    "oracle_dagger": "Oracle†",
    "sobel_dagger": "Sobel†",
    "mlnav_dagger_ff": "MLNav†-FF",
    "oracle_dagger_ff": "Oracle†-FF",
}

# MLNav paper Table I (1,500 terrains): metric -> terrain class -> variant -> value.
# Only the cells the paper prints; overthink rate is given for complex terrain alone.
PAPER_TABLE_I: dict[str, dict[str, dict[str, float]]] = {
    "success_rate_pct": {
        "benign": dict(
            zip(PAPER_VARIANTS[:7], (100.0, 99.5, 99.4, 99.9, 99.9, 98.5, 99.7), strict=True)
        ),
        "complex": dict(
            zip(PAPER_VARIANTS[:7], (69.9, 72.5, 69.0, 69.3, 73.9, 59.9, 78.8), strict=True)
        ),
    },
    "ace_checks_per_cycle": {
        "benign": dict(zip(PAPER_VARIANTS[:7], (275, 262, 74, 39, 58, 78, 70), strict=True)),
        "complex": dict(zip(PAPER_VARIANTS[:7], (377, 283, 216, 90, 142, 164, 317), strict=True)),
    },
    "overthink_rate_pct": {
        "complex": dict(
            zip(PAPER_VARIANTS[:7], (20.0, 7.1, 19.0, 6.5, 10.3, 15.6, 12.6), strict=True)
        ),
    },
}

# Table I rows: the paper's four metrics, then SPEC §8's additions.
TABLE_ROWS = (
    ("success_rate_pct", "Success rate (%)"),
    ("path_inefficiency_pct", "Path inefficiency (%)"),
    ("ace_checks_per_cycle", "ACE checks per cycle"),
    ("overthink_rate_pct", "Overthink rate (%)"),
    ("paths_evaluated_per_cycle", "Paths evaluated per cycle"),
    ("first_pass_rank_mean", "First passing path rank"),
    ("planning_ms_per_cycle", "Planning time per cycle (ms, median)"),
    ("safety_violations", "Safety violations"),
)
FIGURE_METRICS = (
    "success_rate_pct",
    "path_inefficiency_pct",
    "ace_checks_per_cycle",
    "overthink_rate_pct",
)
CLASS_ORDER = ("benign", "complex")


# --- inputs -----------------------------------------------------------------------------------
@dataclass
class VariantRun:
    """One variant's evaluation: ``<eval_dir>/<name>/aggregate.json`` and its trial rows."""

    name: str
    folder: Path
    aggregate: dict[str, Any]
    trials: list[dict[str, Any]]

    @property
    def label(self) -> str:
        return VARIANT_LABELS.get(self.name, self.name)

    @property
    def config(self) -> dict[str, Any]:
        return self.aggregate.get("config") or {}

    def metric(self, terrain_class: str, metric: str) -> float:
        """Mean of ``metric`` on ``terrain_class`` ("all": every class pooled); NaN if absent."""
        return _num(self._block(terrain_class).get(metric))

    def interval(self, terrain_class: str, metric: str) -> tuple[float, float]:
        lo_hi = self._block(terrain_class).get(f"{metric}_ci") or (None, None)
        return _num(lo_hi[0]), _num(lo_hi[1])

    def _block(self, terrain_class: str) -> Mapping[str, Any]:
        if terrain_class == "all":
            return self.aggregate.get("all") or {}
        return (self.aggregate.get("by_class") or {}).get(terrain_class) or {}


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


def variant_order(names: Iterable[str]) -> list[str]:
    """The paper's columns first, in its order, then any other run alphabetically."""
    names = set(names)
    return [n for n in PAPER_VARIANTS if n in names] + sorted(names - set(PAPER_VARIANTS))


def class_order(names: Iterable[str]) -> list[str]:
    """benign, complex, then the others (e.g. ``dem:<name>``) alphabetically."""
    names = set(names)
    return [c for c in CLASS_ORDER if c in names] + sorted(names - set(CLASS_ORDER))


def load_runs(eval_dir: str | Path) -> list[VariantRun]:
    """Every ``<eval_dir>/<variant>/`` holding an ``aggregate.json``, in :func:`variant_order`."""
    from mlnav.sim.montecarlo import read_trials_csv

    eval_dir = Path(eval_dir)
    fix = "run python -m pipelines.evaluate first (or set eval_dir=<folder of the runs>)"
    if not eval_dir.is_dir():
        raise ValueError(f"no evaluation folder {eval_dir}: {fix}")
    folders = {p.parent.name: p.parent for p in eval_dir.glob("*/aggregate.json")}
    if not folders:
        raise ValueError(f"{eval_dir} holds no <variant>/aggregate.json: {fix}")
    runs = []
    for name in variant_order(folders):
        folder = folders[name]
        csv = folder / "trials.csv"
        runs.append(
            VariantRun(
                name,
                folder,
                json.loads((folder / "aggregate.json").read_text()),
                read_trials_csv(csv) if csv.is_file() else [],
            )
        )
    return runs


def run_classes(runs: Sequence[VariantRun]) -> list[str]:
    return class_order(c for r in runs for c in (r.aggregate.get("by_class") or {}))


# --- numbers ----------------------------------------------------------------------------------
def fmt(x: float) -> str:
    """A metric value with about three significant digits ("–" when unknown)."""
    if x is None or not math.isfinite(x):
        return "–"
    if abs(x) >= 100:
        return f"{x:.0f}"
    return f"{x:.1f}" if abs(x) >= 10 else f"{x:.2f}"


def table_cell(run: VariantRun, terrain_class: str, metric: str) -> str:
    """Cell text: "mean [lo, hi]" (95 % CI), the paper's value in parentheses where it has one."""
    paper = PAPER_TABLE_I.get(metric, {}).get(terrain_class, {}).get(run.name)
    if metric == "safety_violations":
        v = run.metric(terrain_class, metric)
        text = "–" if math.isnan(v) else f"{int(v)}"
    else:
        mean = run.metric(terrain_class, metric)
        lo, hi = run.interval(terrain_class, metric)
        text = fmt(mean) if math.isnan(lo) else f"{fmt(mean)} [{fmt(lo)}, {fmt(hi)}]"
    return text if paper is None else f"{text} ({paper:g})"


def table_one(runs: Sequence[VariantRun], classes: Sequence[str]) -> Table:
    """Paper Table I: rows metric × terrain class, one column per variant."""
    header = ["Metric", "Terrain"] + [
        f"{r.name} ({r.label})" if r.label != r.name else r.name for r in runs
    ]
    rows = [
        [label, cls, *(table_cell(r, cls, metric) for r in runs)]
        for metric, label in TABLE_ROWS
        for cls in classes
    ]
    return Table(header, rows, ["l", "l"] + ["r"] * len(runs))


@dataclass(frozen=True)
class Target:
    """One of the project's targets, measured: ``status`` is PASS, MISS, n/a or info."""

    name: str
    terrain_class: str
    measured: str
    goal: str
    status: str


def _ratio(a: float, b: float) -> float:
    return a / b if math.isfinite(a) and math.isfinite(b) and b > 0 else float("nan")


def targets(runs: Sequence[VariantRun], classes: Sequence[str]) -> list[Target]:
    """MLNav† against Baseline and Oracle†, per class, and the safety violations of every run.

    - ACE checks of MLNav† / Baseline ≤ 0.1 on complex terrain (other classes: shown only);
    - success rate of MLNav† ≥ Baseline's;
    - ACE checks of MLNav† / Oracle† ≤ 1.5;
    - safety violations summed over every variant and class = 0.

    The same rows for MLNav†-FF (fail-first ACE order) against Baseline and Oracle†-FF follow
    when MLNav†-FF was evaluated. A target whose variants were not evaluated (or whose
    numbers are NaN) is "n/a".
    """
    by = {r.name: r for r in runs}
    checks = "ace_checks_per_cycle"

    def verdict(value: float, ok: bool) -> str:
        return "n/a" if not math.isfinite(value) else ("PASS" if ok else "MISS")

    def target(name: str, cls: str, goal: str, needs: tuple[str, str], measure) -> Target:
        lacking = [n for n in needs if n not in by]
        if lacking:
            return Target(name, cls, f"no {' or '.join(lacking)} run", goal, "n/a")
        measured, status = measure(by[needs[0]], by[needs[1]])
        return Target(name, cls, measured, goal, status)

    def vs_baseline_checks(ml: VariantRun, base: VariantRun, cls: str) -> tuple[str, str]:
        a, b = ml.metric(cls, checks), base.metric(cls, checks)
        q = _ratio(a, b)
        # The project's target is for complex terrain; elsewhere the ratio is shown only.
        if cls == "complex":
            status = verdict(q, q <= 0.1)
        else:
            status = "info" if math.isfinite(q) else "n/a"
        return f"{q:.3f} = {fmt(a)} / {fmt(b)}", status

    def vs_baseline_success(ml: VariantRun, base: VariantRun, cls: str) -> tuple[str, str]:
        a, b = ml.metric(cls, "success_rate_pct"), base.metric(cls, "success_rate_pct")
        return f"{fmt(a)} vs {fmt(b)}", verdict(a - b, a >= b)

    def vs_oracle_checks(ml: VariantRun, oracle: VariantRun, cls: str) -> tuple[str, str]:
        a, b = ml.metric(cls, checks), oracle.metric(cls, checks)
        q = _ratio(a, b)
        return f"{q:.2f} = {fmt(a)} / {fmt(b)}", verdict(q, q <= 1.5)

    pairs = [("mlnav_dagger", "oracle_dagger")]
    if "mlnav_dagger_ff" in by:
        pairs.append(("mlnav_dagger_ff", "oracle_dagger_ff"))
    out = []
    for ml, oracle in pairs:
        ml_l, or_l = VARIANT_LABELS[ml], VARIANT_LABELS[oracle]
        for cls in classes:
            out += [
                target(
                    f"ACE checks {ml_l} / Baseline",
                    cls,
                    "≤ 0.1" if cls == "complex" else "≤ 0.1 on complex only",
                    (ml, "baseline"),
                    lambda a, b, c=cls: vs_baseline_checks(a, b, c),
                ),
                target(
                    f"Success rate {ml_l} vs Baseline (%)",
                    cls,
                    "≥ Baseline",
                    (ml, "baseline"),
                    lambda a, b, c=cls: vs_baseline_success(a, b, c),
                ),
                target(
                    f"ACE checks {ml_l} / {or_l}",
                    cls,
                    "≤ 1.5",
                    (ml, oracle),
                    lambda a, b, c=cls: vs_oracle_checks(a, b, c),
                ),
            ]
    total = sum(int(np.nansum([r.metric(c, "safety_violations") for c in classes])) for r in runs)
    out.append(
        Target(
            f"Safety violations, all {len(runs)} variants",
            "all",
            str(total),
            "= 0",
            "PASS" if total == 0 else "MISS",
        )
    )
    return out


# --- document blocks --------------------------------------------------------------------------
@dataclass
class Heading:
    level: int
    text: str


@dataclass
class Paragraph:
    text: str  # inline markdown: `code`, **bold**


@dataclass
class Bullets:
    items: list[str]


@dataclass
class Table:
    header: list[str]
    rows: list[list[str]]
    align: list[str] = field(default_factory=list)  # "l" | "r" | "c" per column


@dataclass
class Image:
    path: Path  # a PNG, referenced relative to results.md, embedded in index.html
    caption: str


@dataclass
class Markdown:
    """Markdown from elsewhere (``models.md``): copied verbatim, converted for HTML."""

    text: str


Block = Heading | Paragraph | Bullets | Table | Image | Markdown


def _md_escape_cell(text: str) -> str:
    return text.replace("|", "\\|")


def to_markdown(blocks: Sequence[Block], base: Path) -> str:
    """The blocks as markdown; images relative to the folder ``base``."""
    out = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append(f"{'#' * b.level} {b.text}")
        elif isinstance(b, Paragraph):
            out.append(b.text)
        elif isinstance(b, Bullets):
            out.append("\n".join(f"- {i}" for i in b.items))
        elif isinstance(b, Table):
            sep = {"l": "---", "r": "---:", "c": ":---:"}
            align = b.align or ["l"] * len(b.header)
            lines = [
                "| " + " | ".join(_md_escape_cell(h) for h in b.header) + " |",
                "|" + "|".join(sep[a] for a in align) + "|",
            ]
            lines += ["| " + " | ".join(_md_escape_cell(c) for c in r) + " |" for r in b.rows]
            out.append("\n".join(lines))
        elif isinstance(b, Image):
            rel = os.path.relpath(b.path, base).replace(os.sep, "/")
            out.append(f"![{b.caption}]({rel})\n\n*{b.caption}*")
        elif isinstance(b, Markdown):
            out.append(b.text.strip())
    return "\n\n".join(out) + "\n"


def _split_row(line: str) -> list[str]:
    s = line.strip()
    s = s[1:] if s.startswith("|") else s
    s = s[:-1] if s.endswith("|") and not s.endswith("\\|") else s
    cells = re.split(r"(?<!\\)\|", s)
    return [c.strip().replace("\\|", "|") for c in cells]


def parse_markdown(text: str) -> list[Block]:
    """The subset of markdown ``models.md`` uses: headings, paragraphs, lists, pipe tables."""
    blocks: list[Block] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].rstrip()
        if not line.strip():
            i += 1
        elif m := re.match(r"^(#{1,6})\s+(.*)$", line):
            blocks.append(Heading(len(m.group(1)), m.group(2).strip()))
            i += 1
        elif line.lstrip().startswith("|"):
            rows = []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                rows.append(_split_row(lines[i]))
                i += 1
            align = []
            if len(rows) > 1 and all(re.fullmatch(r":?-+:?", c) for c in rows[1]):
                align = [
                    "c"
                    if c.startswith(":") and c.endswith(":")
                    else "r"
                    if c.endswith(":")
                    else "l"
                    for c in rows[1]
                ]
                rows.pop(1)
            blocks.append(Table(rows[0], rows[1:], align))
        elif re.match(r"^\s*[-*]\s+", line):
            items = []
            while i < len(lines) and re.match(r"^\s*[-*]\s+", lines[i]):
                items.append(re.sub(r"^\s*[-*]\s+", "", lines[i]).strip())
                i += 1
            blocks.append(Bullets(items))
        else:
            para = []
            while (
                i < len(lines)
                and lines[i].strip()
                and not re.match(r"^(#{1,6}\s|\s*\||\s*[-*]\s)", lines[i])
            ):
                para.append(lines[i].strip())
                i += 1
            blocks.append(Paragraph(" ".join(para)))
    return blocks


def inline_html(text: str) -> str:
    """Inline markdown (`code`, **bold**, *italic*) as escaped HTML."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for p in parts:
        if len(p) >= 2 and p.startswith("`") and p.endswith("`"):
            out.append(f"<code>{html.escape(p[1:-1])}</code>")
            continue
        p = html.escape(p, quote=False)
        p = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", p)
        p = re.sub(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])", r"<em>\1</em>", p)
        out.append(p)
    return "".join(out)


_STATUS_CLASS = {"PASS": "pass", "MISS": "miss"}
_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1400px; padding: 0 1em;
       color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; vertical-align: top; }
th { background: #f0f0f0; }
td.r { text-align: right; white-space: nowrap; } td.c { text-align: center; }
tr:nth-child(even) td { background: #fafafa; }
td.pass { background: #d9f2d9 !important; font-weight: bold; }
td.miss { background: #f8d7d7 !important; font-weight: bold; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; }
code { background: #f4f4f4; padding: 0 0.2em; }
footer { margin-top: 3em; font-size: 0.8em; color: #666; border-top: 1px solid #ccc; }
"""


def _html_blocks(blocks: Sequence[Block]) -> list[str]:
    out = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append(f"<h{b.level}>{inline_html(b.text)}</h{b.level}>")
        elif isinstance(b, Paragraph):
            out.append(f"<p>{inline_html(b.text)}</p>")
        elif isinstance(b, Bullets):
            out.append("<ul>" + "".join(f"<li>{inline_html(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Table):
            align = b.align or ["l"] * len(b.header)
            head = "".join(f"<th>{inline_html(h)}</th>" for h in b.header)
            body = []
            for r in b.rows:
                cells = []
                for j, c in enumerate(r):
                    cls = _STATUS_CLASS.get(c, align[j] if j < len(align) else "l")
                    cells.append(f'<td class="{cls}">{inline_html(c)}</td>')
                body.append("<tr>" + "".join(cells) + "</tr>")
            out.append(
                f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"
            )
        elif isinstance(b, Image):
            data = base64.b64encode(Path(b.path).read_bytes()).decode("ascii")
            cap = inline_html(b.caption)
            out.append(
                f'<figure><img alt="{html.escape(b.caption)}" src="data:image/png;base64,{data}">'
                f"<figcaption>{cap}</figcaption></figure>"
            )
        elif isinstance(b, Markdown):
            out += _html_blocks(parse_markdown(b.text))
    return out


def to_html(blocks: Sequence[Block], title: str, footer: str) -> str:
    """A self-contained page: inline CSS, pictures as base64 PNG, no external resources."""
    body = "\n".join(_html_blocks(blocks))
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"{body}\n<footer><p>{inline_html(footer)}</p></footer>\n</body>\n</html>\n"
    )


# --- figures ----------------------------------------------------------------------------------
def plot_metric_bars(
    runs: Sequence[VariantRun], classes: Sequence[str], metric: str, path: Path
) -> Path:
    """Grouped bars (terrain class × variant) of one metric with 95 % CI error bars; the
    paper's values as black ticks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mlnav.report.pictures import save_figure

    label = dict(TABLE_ROWS)[metric]
    n = max(len(runs), 1)
    width = 0.8 / n
    x = np.arange(len(classes), dtype=float)
    # constrained layout keeps the legend outside the axes in the picture
    fig, ax = plt.subplots(
        figsize=(max(7.0, 3.5 + 0.45 * n * len(classes)), 4.2), layout="constrained"
    )
    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    paper_labelled = False
    for i, r in enumerate(runs):
        xs = x - 0.4 + width * (i + 0.5)
        mean = np.array([r.metric(c, metric) for c in classes])
        ci = np.array([r.interval(c, metric) for c in classes]).reshape(-1, 2)
        err = np.stack([mean - ci[:, 0], ci[:, 1] - mean])
        err = np.where(np.isfinite(err), np.clip(err, 0, None), 0.0)
        ax.bar(
            xs,
            np.nan_to_num(mean),
            width,
            yerr=err,
            capsize=2,
            color=cmap(i % cmap.N),
            label=r.label if r.label == r.name else f"{r.label} ({r.name})",
        )
        for xi, c in zip(xs, classes, strict=True):
            paper = PAPER_TABLE_I.get(metric, {}).get(c, {}).get(r.name)
            if paper is not None:
                ax.plot(
                    [xi - width / 2, xi + width / 2],
                    [paper, paper],
                    color="black",
                    lw=2,
                    label=None if paper_labelled else "paper (1,500 terrains)",
                )
                paper_labelled = True
    ax.set_xticks(x)
    ax.set_xticklabels(classes)
    ax.set_ylabel(label)
    ax.set_title(f"{label}: mean, 95 % CI", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return save_figure(fig, path)


# --- example drives ---------------------------------------------------------------------------
def compose_eval_config(experiment: str, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """The ``conf/evaluate.yaml`` config of ``experiment`` (plus ``overrides``), resolved.

    Works inside a running ``@hydra.main`` app too: its global Hydra state is set aside and
    put back afterwards.
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.initialize import get_gh_backup, restore_gh_from_backup
    from omegaconf import OmegaConf

    backup = get_gh_backup()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
            cfg = compose("evaluate", overrides=[f"experiment={experiment}", *overrides])
    finally:
        restore_gh_from_backup(backup)
    return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]


def pick_examples(trials: Sequence[Mapping[str, Any]]) -> list[tuple[str, Mapping[str, Any]]]:
    """(kind, row): the best success (fewest ACE checks per cycle), the worst success (highest
    path inefficiency, else most checks) and a failure (a safety violation first)."""

    def val(r: Mapping[str, Any], k: str) -> float:
        v = r.get(k)
        return float(v) if isinstance(v, int | float) and math.isfinite(v) else float("nan")

    ok = [r for r in trials if r.get("success") is True]
    out: list[tuple[str, Mapping[str, Any]]] = []
    ranked = [r for r in ok if math.isfinite(val(r, "ace_checks_per_cycle"))]
    if ranked:
        best = min(ranked, key=lambda r: val(r, "ace_checks_per_cycle"))
        out.append(("best", best))
        rest = [r for r in ok if r is not best]
        ineff = [r for r in rest if math.isfinite(val(r, "path_inefficiency_pct"))]
        checks = [r for r in rest if math.isfinite(val(r, "ace_checks_per_cycle"))]
        if ineff:
            out.append(("worst", max(ineff, key=lambda r: val(r, "path_inefficiency_pct"))))
        elif checks:
            out.append(("worst", max(checks, key=lambda r: val(r, "ace_checks_per_cycle"))))
    failed = [r for r in trials if r.get("success") is not True]
    if failed:
        failed.sort(key=lambda r: r.get("outcome") != "safety_violation")
        out.append(("failure", failed[0]))
    return out


def rerun_trial(cfg: Mapping[str, Any], spec: Any) -> tuple[Any, Any, Any]:
    """Drive the trial ``spec`` again exactly as the Monte Carlo did
    (:meth:`mlnav.sim.montecarlo.TrialWorker.drive`), keeping what it draws:
    (trial, planner, truth)."""
    from mlnav.sim.montecarlo import TrialWorker

    trial, planner, truth, _ = TrialWorker(cfg).drive(spec)
    return trial, planner, truth


def _spec_of(row: Mapping[str, Any], specs: Mapping[str, Any]) -> Any:
    from mlnav.sim.montecarlo import TrialSpec, _pair_seed

    spec = specs.get(str(row["trial_id"]))
    if spec is not None:
        return spec
    seed, pair = int(row["terrain_seed"]), int(row["pair_index"])
    return TrialSpec(
        str(row["trial_id"]),
        str(row["terrain_name"]),
        int(row["terrain_index"]),
        seed,
        pair,
        _pair_seed(seed, pair),
    )


def _same_drive(row: Mapping[str, Any], m: Mapping[str, Any]) -> bool:
    a, b = float(row["ace_checks_per_cycle"]), float(m["ace_checks_per_cycle"])
    same_checks = (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-9)
    return row["outcome"] == m["outcome"] and int(row["cycles"]) == m["cycles"] and same_checks


def draw_examples(
    run: VariantRun, overrides: Sequence[str], fig_dir: Path
) -> tuple[list[Image], list[str]]:
    """Re-drive the example trials of ``run`` and draw them; returns (pictures, notes).

    The config is composed from the run's experiment and ``overrides``; when its fingerprint
    differs from the run's, the drives would not be the recorded ones, so none is drawn.
    """
    from hydra.errors import HydraException

    from mlnav.sim.drive import plot_drive
    from mlnav.sim.montecarlo import config_fingerprint, plan_trials

    experiment = run.aggregate.get("experiment") or run.name
    if not run.trials:
        return [], [f"No example drives: {run.folder}/trials.csv is missing."]
    try:
        cfg = compose_eval_config(str(experiment), overrides)
    except HydraException as e:
        return [], [f"No example drives: composing `experiment={experiment}` failed: {e}"]
    fp, recorded = config_fingerprint(cfg), run.config.get("fingerprint")
    if fp != recorded:
        shown = " ".join(overrides) or "(none)"
        return [], [
            f"No example drives for `{run.name}`: the config composed from "
            f"`experiment={experiment}` and eval_overrides {shown} has fingerprint `{fp}`, the "
            f"run's is `{recorded}`: the config or the mlnav code differ from the evaluation's, so "
            "the drives would not be the recorded ones. Pass the evaluation's overrides "
            "(`'eval_overrides=[\"scale=test\"]'`) and report with the code that evaluated."
        ]
    specs = {s.trial_id: s for s in plan_trials(cfg)}
    images, notes = [], []
    for kind, row in pick_examples(run.trials):
        try:
            trial, planner, truth = rerun_trial(cfg, _spec_of(row, specs))
        except (OSError, ValueError) as e:
            notes.append(f"No {kind} drive of `{run.name}` ({row['trial_id']}): {e}")
            continue
        m = trial.metrics()
        title = (
            f"{run.label} {kind}: {row['trial_id']} ({row['terrain_class']}), {m['outcome']}, "
            f"{m['driven_m']:.1f} m driven of {m['straight_m']:.1f} m, "
            f"{m['ace_checks_per_cycle']:.0f} ACE checks/cycle"
        )
        png = plot_drive(trial, planner, truth, title, fig_dir / f"drive_{run.name}_{kind}.png")
        images.append(Image(png, title))
        if not _same_drive(row, m):
            notes.append(
                f"The re-driven {row['trial_id']} differs from the recorded trial "
                f"({m['outcome']}, {m['cycles']} cycles, {fmt(m['ace_checks_per_cycle'])} "
                f"checks/cycle; recorded {row['outcome']}, {row['cycles']} cycles, "
                f"{fmt(float(row['ace_checks_per_cycle']))}): the drive is not deterministic."
            )
    if not images and not notes:
        notes.append(f"No example drives: `{run.name}` has no trials to draw.")
    return images, notes


# --- the report -------------------------------------------------------------------------------
@dataclass
class Report:
    markdown: Path
    html: Path
    figures: list[Path]
    targets: list[Target]


def _variants_table(runs: Sequence[VariantRun]) -> Table:
    rows = []
    for r in runs:
        c = r.config
        rows.append(
            [
                r.name,
                r.label if r.name in VARIANT_LABELS else "–",
                str(r.aggregate.get("trials", len(r.trials))),
                str(c.get("tree", "–")),
                str(c.get("heuristic", "–")),
                f"{c['alpha']:g}" if isinstance(c.get("alpha"), int | float) else "–",
                f"{c['beta']:g}" if isinstance(c.get("beta"), int | float) else "–",
                str(c.get("min_ace_checks", "–")),
                f"`{c.get('fingerprint', '–')}`",
            ]
        )
    header = ["Variant", "Paper", "Trials", "Tree", "Heuristic", "α", "β", "Min ACE checks"]
    return Table(header + ["Fingerprint"], rows, ["l", "l", "r", "l", "l", "r", "r", "r", "l"])


def _provenance(runs: Sequence[VariantRun]) -> str:
    from mlnav.runs import code_version

    versions: dict[str, list[str]] = {}
    for r in runs:
        versions.setdefault(str(r.config.get("code_version", "unknown")), []).append(r.name)
    runs_text = "; ".join(f"`{v}` ({', '.join(n)})" for v, n in versions.items())
    now = dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    return (
        f"Generated {now} by mlnav.report.results (code `{code_version()}`); "
        f"evaluation runs by code {runs_text}."
    )


def build_report(
    eval_dir: str | Path = "reports/eval",
    models_md: str | Path = "reports/models.md",
    out_dir: str | Path = "reports",
    drive_examples: bool = True,
    eval_overrides: Sequence[str] = (),
    drive_variant: str | None = None,
) -> Report:
    """Write ``out_dir/results.md`` (figures in ``out_dir/figures/``) and ``out_dir/index.html``.

    ``eval_overrides``: the overrides the evaluations ran with beyond ``experiment=`` (e.g.
    ``["scale=test"]``), needed to re-drive the example trials; ``drive_variant``: whose
    trials to draw (default ``mlnav_dagger`` if evaluated, else the first variant).
    """
    runs = load_runs(eval_dir)
    classes = run_classes(runs)
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    names = ", ".join(f"`{r.name}`" for r in runs)
    blocks: list[Block] = [
        Heading(1, "MLNav evaluation results"),
        Paragraph(
            f"{len(runs)} variant(s) evaluated in `{eval_dir}`: {names}; terrain classes: "
            f"{', '.join(classes) or 'none'}. Metrics as SPEC §8 and the paper's Table I "
            "define them."
        ),
        Heading(2, "Variants"),
        _variants_table(runs),
        Heading(2, "Table I: closed-loop Monte Carlo evaluation"),
        Paragraph(
            "Each cell: mean [95 % confidence interval] of our trials, the paper's value "
            "(MLNav paper Table I, 1,500 terrains) in parentheses where it prints one. "
            "Intervals: Wilson's score interval for the success rate, a bootstrap over trials "
            "for the others. Path inefficiency counts successful trials only; the overthink "
            "rate is the share of planning cycles with more than 275 ACE checks."
        ),
        table_one(runs, classes),
        Heading(2, "Targets"),
    ]
    tg = targets(runs, classes)
    blocks.append(
        Table(
            ["Target", "Terrain", "Measured", "Goal", "Status"],
            [[t.name, t.terrain_class, t.measured, t.goal, t.status] for t in tg],
            ["l", "l", "r", "l", "c"],
        )
    )

    blocks.append(Heading(2, "Figures"))
    figures = []
    for metric in FIGURE_METRICS:
        png = plot_metric_bars(runs, classes, metric, fig_dir / f"{metric}.png")
        figures.append(png)
        blocks.append(Image(png, f"{dict(TABLE_ROWS)[metric]} per terrain class and variant"))

    blocks.append(Heading(2, "Table II: heuristic models"))
    models_md = Path(models_md)
    if models_md.is_file():
        blocks.append(Markdown(models_md.read_text()))
    else:
        blocks.append(
            Paragraph(
                f"`{models_md}` not found: the model comparison has not run "
                "(`python -m pipelines.compare`)."
            )
        )

    if drive_examples:
        blocks.append(Heading(2, "Example drives"))
        by = {r.name: r for r in runs}
        if drive_variant and drive_variant not in by:
            raise ValueError(
                f"drive_variant={drive_variant} has no run in {eval_dir}; evaluated: "
                f"{', '.join(by)}"
            )
        chosen = by[drive_variant] if drive_variant else by.get("mlnav_dagger", runs[0])
        blocks.append(
            Paragraph(
                f"Trials of `{chosen.name}` driven again from their seeds: the best success "
                "(fewest ACE checks per cycle), the worst success (highest path inefficiency) "
                "and a failure. Right: the cycle with the most ACE checks, its evaluated "
                "paths coloured by ACE outcome."
            )
        )
        images, notes = draw_examples(chosen, list(eval_overrides), fig_dir)
        figures += [i.path for i in images]
        blocks += images
        if notes:
            blocks.append(Bullets(notes))

    footer = _provenance(runs)
    md = write_atomic(out_dir / "results.md", to_markdown(blocks, out_dir) + f"\n---\n{footer}\n")
    page = write_atomic(out_dir / "index.html", to_html(blocks, "MLNav evaluation results", footer))
    return Report(md, page, figures, tg)
