"""The evaluation report (``pipelines.report``): ``results.md`` and a self-contained
``index.html`` from every variant's Monte Carlo run and the model comparison, and the
generated blocks that committed documents show.

Inputs: ``<eval_dir>/<variant>/aggregate.json`` and ``trials.csv``
(:func:`mlnav.sim.montecarlo.evaluate`), the same of the real-terrain suite in
``real_eval_dir``, ``models.md`` (:mod:`mlnav.report.table2`) and,
for the stage times, ``models.csv`` beside it and the dataset's ``index.json``.

Outputs, in ``out_dir``: ``results.md`` (pictures beside it in ``figures/``), ``index.html``
(pictures embedded) and ``blocks/<name>.md``, the generated blocks (:data:`BLOCK_NAMES`),
each written to a temporary file and renamed. With ``publish_to`` the blocks are also
published into those documents (:mod:`mlnav.report.publish`) and, when one had a block,
the first example drive is copied to ``drive_picture`` (the README's picture).

The page reads top down: the headline results and the targets, Table I one table per
terrain class, Table II, Table III (real terrain, :mod:`mlnav.report.table3`), pictures, and
the provenance (configs, fingerprints, code) last.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from mlnav.io import write_atomic
from mlnav.report import table1, table2, table3
from mlnav.report.document import (
    Block,
    Bullets,
    Heading,
    Image,
    Markdown,
    Paragraph,
    Table,
    markdown_table,
    to_html,
    to_markdown,
)
from mlnav.report.evaluations import (
    VARIANT_LABELS,
    VariantRun,
    evaluation_wall_s,
    load_runs,
    run_classes,
)
from mlnav.report.examples import draw_examples, pick_per_class
from mlnav.report.plots import plot_figures
from mlnav.report.targets import (
    INFLUENCE_NOTE,
    Target,
    influence_pairs,
    influence_table,
    ratios_table,
    safety_line,
    targets,
    targets_table,
)

# The generated blocks, by the document that shows each: README.md's headline,
# docs/evaluation.md's table1, targets and table3, docs/models.md's table2.
BLOCK_NAMES = ("headline", "table1", "targets", "table2", "table3")
TITLE = "MLNav evaluation results"


@dataclass
class Report:
    markdown: Path
    html: Path
    figures: list[Path]
    targets: list[Target]
    blocks: dict[str, str] = field(default_factory=dict)  # generated block name -> markdown
    published: dict[str, list[str]] = field(default_factory=dict)  # document -> blocks


@dataclass
class Inputs:
    """What the report is made of."""

    eval_dir: Path
    runs: list[VariantRun]
    classes: list[str]
    targets: list[Target]
    models_md: Path
    scale: str | None
    stage_minutes: list[tuple[str, float]]
    real: table3.RealTerrain = field(default_factory=lambda: table3.load_real(None))

    @property
    def all_targets(self) -> list[Target]:
        """Table I's targets, then Table III's (none when it was not run)."""
        return [*self.targets, *table3.targets_of(self.real)]

    @property
    def influence(self) -> Table | None:
        """The drives that carry the checks ratios most (None when no ratio has trials)."""
        return influence_table(influence_pairs(self.runs, self.classes, self.real.runs))

    @property
    def models_text(self) -> str | None:
        return self.models_md.read_text() if self.models_md.is_file() else None


# --- provenance -------------------------------------------------------------------------------
def scale_of(overrides: Sequence[str]) -> str | None:
    """The value of a ``scale=`` override, None without one."""
    for o in overrides:
        if m := re.fullmatch(r"\+*scale=(\S+)", str(o).strip()):
            return m.group(1)
    return None


def command_of(scale: str | None) -> str:
    """The command that reproduces a run of ``scale`` with the pipeline."""
    if scale == "demo":
        return "`make demo` (`dvc repro` at params.yaml's `scale: demo`)"
    if scale == "full":
        return "`make full` (`dvc repro` at params.yaml's `scale: full`, every variant)"
    if scale is None:
        return "`python -m pipelines.report` (scale unknown: no `scale=` in eval_overrides)"
    return (
        f"`python -m pipelines.set_params scale={scale}`, then `dvc repro` (docs/reproduction.md)"
    )


def code_versions(runs: Sequence[VariantRun]) -> dict[str, list[str]]:
    """Code version -> the variants it evaluated."""
    versions: dict[str, list[str]] = {}
    for r in runs:
        versions.setdefault(str(r.config.get("code_version", "unknown")), []).append(r.name)
    return versions


def _short(version: str) -> str:
    sha, dirty = version.removesuffix("-dirty"), version.endswith("-dirty")
    return (sha[:12] if re.fullmatch(r"[0-9a-f]{40}", sha) else sha) + ("-dirty" if dirty else "")


def stage_minutes(
    runs: Sequence[VariantRun],
    models_csv: Path,
    dataset_dir: Path | None,
    real_runs: Sequence[VariantRun] = (),
) -> list[tuple[str, float]]:
    """(stage, minutes) of the stages that record their run time: the dataset's last run
    (``index.json``), training and refining (``models.csv``), Table I's and Table III's
    evaluations (``aggregate.json``, every sitting of a resumed one:
    :func:`mlnav.report.evaluations.evaluation_wall_s`); a stage without a record is left
    out."""
    out = []
    index = dataset_dir / "index.json" if dataset_dir else None
    if index is not None and index.is_file():
        seconds = json.loads(index.read_text()).get("generation_seconds_this_run")
        if isinstance(seconds, int | float):
            out.append(("dataset", seconds / 60))
    if models_csv.is_file():
        with models_csv.open() as f:
            minutes = [float(r["train_minutes"]) for r in csv.DictReader(f)]
        out.append((f"training ({len(minutes)} models)", sum(minutes)))
    for name, group in (("evaluation", runs), ("real-terrain evaluation", real_runs)):
        walls = [evaluation_wall_s(r.aggregate) for r in group]
        walls = [w for w in walls if math.isfinite(w)]
        if walls:
            out.append((f"{name} ({len(walls)} variants)", sum(walls) / 60))
    return out


def _stage_times_text(minutes: Sequence[tuple[str, float]]) -> str:
    if not minutes:
        return "No stage recorded its run time."
    parts = ", ".join(f"{name} {m:.1f} min" for name, m in minutes)
    total = sum(m for _, m in minutes)
    return (
        f"Run times the stages recorded: {parts}; {total:.1f} min in all "
        "(compare, export and report are not timed)."
    )


def scale_line(scale: str | None) -> str:
    return f"Scale **{scale or 'unknown'}**, command {command_of(scale)}"


def provenance_line(inp: Inputs) -> str:
    """Which scale, command, runs and code the figures are of (no clock time: a rerun of the
    same inputs gives the same text)."""
    n = {int(r.aggregate.get("trials", len(r.trials))) for r in inp.runs}
    trials = f"{n.pop()} trials" if len(n) == 1 else "trials"
    # A terrain with nowhere to stand is the same for every variant (it depends on the
    # terrain and ACE only): no drive, left out of every figure.
    none = {int((r.aggregate.get("all") or {}).get("no_start") or 0) for r in inp.runs}
    k = none.pop() if len(none) == 1 else 0
    left_out = f" ({k} without a start, left out of every figure)" if k else ""
    code = ", ".join(f"`{_short(v)}`" for v in code_versions(inp.runs))
    return (
        f"{scale_line(inp.scale)}: {len(inp.runs)} variants, {trials} each on "
        f"{', '.join(inp.classes) or 'no'} terrain{left_out}, evaluated by code {code}."
    )


def variants_table(runs: Sequence[VariantRun]) -> Table:
    """Every variant's config: tree, heuristic, cost weights, fingerprint."""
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


def footer_line(runs: Sequence[VariantRun]) -> str:
    from mlnav.runs import code_version

    runs_text = "; ".join(f"`{v}` ({', '.join(n)})" for v, n in code_versions(runs).items())
    now = dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    return (
        f"Generated {now} by mlnav.report (code `{code_version()}`); "
        f"evaluation runs by code {runs_text}."
    )


# --- sections of the page ---------------------------------------------------------------------
def models_body(models_md: str) -> str:
    """``models.md`` without its title: the report gives Table II its own heading."""
    return re.sub(r"\A\s*#[^\n]*\n", "", models_md).strip()


def _missing_models(models_md: Path) -> Paragraph:
    return Paragraph(
        f"`{models_md}` not found: the model comparison has not run "
        "(`python -m pipelines.compare`)."
    )


def headline_section(inp: Inputs) -> list[Block]:
    blocks: list[Block] = [
        Heading(2, "Headline"),
        Paragraph(provenance_line(inp)),
        Paragraph(
            "Success rate and ACE checks per planning cycle: our mean, the paper's value "
            "(1,500 terrains) in parentheses. Full Table I with confidence intervals below."
        ),
        table1.headline_table(inp.runs, inp.classes),
    ]
    text = inp.models_text
    compact = table2.headline_table(text) if text else None
    if compact is not None:
        blocks += [Paragraph("Heuristic models (Table II, main columns):"), compact]
    return blocks


def influence_section(inp: Inputs) -> list[Block]:
    table = inp.influence
    if table is None:
        return []
    return [Heading(3, "The drives that carry the ratios"), Paragraph(INFLUENCE_NOTE), table]


def table_one_section(inp: Inputs) -> list[Block]:
    blocks: list[Block] = [
        Heading(2, "Table I: closed-loop Monte Carlo evaluation"),
        Paragraph(table1.TABLE_NOTE),
    ]
    for cls, t in table1.table_one(inp.runs, inp.classes):
        blocks += [Heading(3, f"Terrain: {cls}"), t]
    return blocks


def table_two_section(inp: Inputs) -> list[Block]:
    text = inp.models_text
    body = Markdown(models_body(text)) if text else _missing_models(inp.models_md)
    return [Heading(2, "Table II: heuristic models"), body]


def _subheading(text: str) -> Block:
    return Heading(3, text)


def _bold(text: str) -> Block:
    """A generated block's subheading: bold, so it sits under the document's own heading."""
    return Paragraph(f"**{text}**")


def table_three_body(inp: Inputs, subheading: Callable[[str], Block] = _subheading) -> list[Block]:
    """Table III without its heading: the note, a table per window and pooled, the paper's
    Table III, the pooled ratio and the targets; or why it was not run."""
    real = inp.real
    if real.not_run:
        return [Paragraph(table3.not_run_line(real))]
    blocks: list[Block] = [Paragraph(real_provenance_line(real)), Paragraph(table3.TABLE_NOTE)]
    if line := table3.skipped_line(real):
        blocks.append(Paragraph(line))
    for cls, t in table3.window_tables(real):
        title = "all windows pooled (real)" if cls == table3.REAL else cls
        blocks += [subheading(f"Terrain: {title}"), t]
    return blocks + [
        subheading("Paper Table III (Perseverance, Sols 122 and 178)"),
        table3.paper_table(),
        Paragraph(table3.checks_ratio_line(real)),
        targets_table(table3.targets_of(real)),
    ]


def real_provenance_line(real: table3.RealTerrain) -> str:
    code = ", ".join(f"`{_short(v)}`" for v in code_versions(real.runs))
    return (
        f"{len(real.runs)} variants evaluated in `{real.eval_dir}` on {len(real.windows)} "
        f"windows, by code {code}."
    )


def table_three_section(inp: Inputs, images: Sequence[Image], notes: Sequence[str]) -> list[Block]:
    blocks: list[Block] = [Heading(2, "Table III: real terrain"), *table_three_body(inp)]
    if images or notes:
        drives = "A trial of each window driven again from its seed, over its shaded relief:"
        blocks.append(Paragraph(drives))
    return blocks + list(images) + ([Bullets(list(notes))] if notes else [])


def draw_real_examples(
    real: table3.RealTerrain, overrides: Sequence[str], fig_dir: Path
) -> tuple[list[Image], list[str]]:
    """A drive of each window by MLNav† (else the first variant), as the suite ran it."""
    if real.not_run:
        return [], []
    chosen = choose_drive_variant(real.runs, None, real.eval_dir or Path())
    return draw_examples(
        chosen,
        [*overrides, "terrain=real"],
        fig_dir,
        picks=pick_per_class(chosen.trials),
        prefix="real_drive",
    )


def figure_section(inp: Inputs, figures: Sequence[Path]) -> list[Block]:
    blocks: list[Block] = [Heading(2, "Figures")]
    for png in figures:
        label = table1.METRIC_LABELS[png.stem]
        blocks.append(Image(png, f"{label} per terrain class and variant"))
    return blocks


def choose_drive_variant(runs: Sequence[VariantRun], name: str | None, eval_dir: Path):
    by = {r.name: r for r in runs}
    if name and name not in by:
        raise ValueError(
            f"drive_variant={name} has no run in {eval_dir}; evaluated: {', '.join(by)}"
        )
    return by[name] if name else by.get("mlnav_dagger", runs[0])


def drives_section(chosen: VariantRun, images: list[Image], notes: list[str]) -> list[Block]:
    blocks: list[Block] = [
        Heading(2, "Example drives"),
        Paragraph(
            f"Trials of `{chosen.name}` driven again from their seeds: the best success "
            "(fewest ACE checks per cycle), the worst success (highest path inefficiency) "
            "and a failure. Right: the cycle with the most ACE checks, its evaluated "
            "paths coloured by ACE outcome."
        ),
        *images,
    ]
    return blocks + ([Bullets(notes)] if notes else [])


def provenance_section(inp: Inputs) -> list[Block]:
    names = ", ".join(f"`{r.name}`" for r in inp.runs)
    return [
        Heading(2, "Provenance"),
        Paragraph(
            f"{len(inp.runs)} variant(s) evaluated in `{inp.eval_dir}`: {names}; terrain "
            f"classes: {', '.join(inp.classes) or 'none'}. Metrics as docs/evaluation.md and "
            f"the paper's Table I define them. {_stage_times_text(inp.stage_minutes)}"
        ),
        variants_table(inp.runs),
    ]


# --- generated blocks -------------------------------------------------------------------------
def generated_blocks(inp: Inputs) -> dict[str, str]:
    """The Markdown of every :data:`BLOCK_NAMES` block: what the documents show, each naming
    the scale, the command and the code its figures are of."""
    about = f"*Generated by the report stage.* {provenance_line(inp)}"
    models_about = f"*Generated by the compare and report stages.* {scale_line(inp.scale)}."
    real_about = f"*Generated by the report stage.* {scale_line(inp.scale)}."
    text = inp.models_text
    compact = table2.headline_table(text) if text else None
    # MLNav†'s targets (and Oracle†'s figures beside them); the fail-first variants' are in
    # the targets table.
    pair = ("mlnav_dagger", "oracle_dagger")
    headline_targets = [t for t in inp.targets if t.variants and t.variants[0] in pair]
    headline = [
        about,
        "Success rate (%) and ACE checks per planning cycle: our mean, the paper's (1,500 "
        "terrains) in parentheses.",
        markdown_table(table1.headline_table(inp.runs, inp.classes)),
        "Ratios of means over the same trials, with paired 95 % bootstrap intervals over "
        "terrains, against the project's targets (the fail-first variants' in the targets "
        "table):",
        markdown_table(ratios_table(headline_targets, inp.classes)),
        safety_line(inp.targets) + ".",
        table3.headline_line(inp.real),
    ]
    if compact is not None:
        headline += ["Heuristic models (Table II):", markdown_table(compact)]
    headline.append(_stage_times_text(inp.stage_minutes))
    tables = [
        f"**Terrain: {cls}**\n\n{markdown_table(t)}"
        for cls, t in table1.table_one(inp.runs, inp.classes)
    ]
    models = models_body(text) if text else to_markdown([_missing_models(inp.models_md)], Path())
    real_body = table_three_body(inp, _bold)
    table = inp.influence
    influence = [INFLUENCE_NOTE, markdown_table(table)] if table is not None else []
    return {
        "headline": "\n\n".join(headline),
        "table1": "\n\n".join([about, table1.TABLE_NOTE, *tables]),
        "targets": "\n\n".join([about, markdown_table(targets_table(inp.all_targets)), *influence]),
        "table2": "\n\n".join([models_about, models.strip()]),
        "table3": "\n\n".join([real_about, to_markdown(real_body, Path()).strip()]),
    }


def publish_blocks(blocks: dict[str, str], documents: Sequence[str | Path]) -> dict[str, list[str]]:
    """Publish ``blocks`` into each existing document: document -> the blocks replaced."""
    from mlnav.report.publish import publish

    return {str(d): publish(d, blocks) for d in documents}


# --- the report -------------------------------------------------------------------------------
def gather_inputs(
    eval_dir: str | Path,
    models_md: str | Path,
    eval_overrides: Sequence[str],
    dataset_dir: str | Path | None,
    real_eval_dir: str | Path | None = None,
) -> Inputs:
    runs = load_runs(eval_dir)
    classes = run_classes(runs)
    models_md = Path(models_md)
    real = table3.load_real(real_eval_dir)
    dataset = Path(dataset_dir) if dataset_dir else None
    minutes = stage_minutes(runs, models_md.with_suffix(".csv"), dataset, real.runs)
    return Inputs(
        Path(eval_dir),
        runs,
        classes,
        targets(runs, classes),
        models_md,
        scale_of(eval_overrides),
        minutes,
        real,
    )


def build_report(
    eval_dir: str | Path = "reports/eval",
    models_md: str | Path = "reports/models.md",
    out_dir: str | Path = "reports",
    drive_examples: bool = True,
    eval_overrides: Sequence[str] = (),
    drive_variant: str | None = None,
    dataset_dir: str | Path | None = None,
    publish_to: Sequence[str | Path] = (),
    drive_picture: str | Path | None = None,
    real_eval_dir: str | Path | None = None,
) -> Report:
    """Write ``out_dir/results.md`` (figures in ``out_dir/figures/``), ``out_dir/index.html``
    and ``out_dir/blocks/<name>.md``; publish the blocks into ``publish_to``.

    ``eval_overrides``: the overrides the evaluations ran with beyond ``experiment=`` (e.g.
    ``["scale=test"]``), needed to re-drive the example trials and naming the scale;
    ``drive_variant``: whose trials to draw (default ``mlnav_dagger`` if evaluated, else the
    first variant); ``dataset_dir``: the dataset whose generation time the provenance shows;
    ``drive_picture``: where the first example drive is copied when a block was published;
    ``real_eval_dir``: Table III's runs on the real-terrain suite (absent or empty: the report
    says Table III was not run, and why).
    """
    inp = gather_inputs(eval_dir, models_md, eval_overrides, dataset_dir, real_eval_dir)
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    figures = plot_figures(inp.runs, inp.classes, fig_dir)
    images: list[Image] = []
    blocks: list[Block] = [
        Heading(1, TITLE),
        *headline_section(inp),
        Heading(2, "Targets"),
        targets_table(inp.all_targets),
        *influence_section(inp),
        *table_one_section(inp),
        *table_two_section(inp),
    ]
    real_images, real_notes = (
        draw_real_examples(inp.real, eval_overrides, fig_dir) if drive_examples else ([], [])
    )
    blocks += table_three_section(inp, real_images, real_notes)
    blocks += figure_section(inp, figures)
    if drive_examples:
        chosen = choose_drive_variant(inp.runs, drive_variant, inp.eval_dir)
        images, notes = draw_examples(chosen, list(eval_overrides), fig_dir)
        blocks += drives_section(chosen, images, notes)
    blocks += provenance_section(inp)
    footer = footer_line(inp.runs)
    md = write_atomic(out_dir / "results.md", to_markdown(blocks, out_dir) + f"\n---\n{footer}\n")
    page = write_atomic(out_dir / "index.html", to_html(blocks, TITLE, footer))
    generated = generated_blocks(inp)
    for name, text in generated.items():
        write_atomic(out_dir / "blocks" / f"{name}.md", text + "\n")
    published = publish_blocks(generated, publish_to)
    if drive_picture and images and any(published.values()):
        write_atomic(drive_picture, images[0].path.read_bytes())
    pictures = figures + [i.path for i in images] + [i.path for i in real_images]
    return Report(md, page, pictures, inp.all_targets, generated, published)
