"""The whole DVC pipeline at scale=test on a copy of the repository: every declared output
exists and is well-formed, the report publishes its generated blocks into the copy's
documents, a second `dvc repro` does nothing, a model config change reruns only what depends
on it, metrics/plots/push/pull work offline."""

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

# Minutes on 2 cores: `make test-slow` (CI's second line), not the fast suite.
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def run(args, cwd, timeout=900):
    env = {
        **os.environ,
        "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",
        "OMP_NUM_THREADS": "1",
        "HF_HUB_OFFLINE": "1",
    }
    r = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    assert r.returncode == 0, f"{args}: {r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r.stdout


def check_file(path: Path) -> None:
    """Well-formed by kind: parses, and holds something."""
    assert path.exists(), f"declared output {path} missing"
    if path.is_dir():
        assert any(path.iterdir()), f"{path} is empty"
        return
    data = path.read_bytes()
    assert data, f"{path} is empty"
    suffix = path.suffix
    if suffix == ".json":
        json.loads(data)
    elif suffix == ".csv":
        rows = list(csv.DictReader(data.decode().splitlines()))
        assert rows, f"{path} has no rows"
    elif suffix == ".png":
        assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    elif suffix == ".html":
        text = data.decode()
        assert "<table" in text and "data:image/png;base64," in text, path
    elif suffix == ".md":
        assert "|" in data.decode(), path
    elif suffix == ".onnx":
        import onnx

        onnx.checker.check_model(onnx.load(str(path)))
    elif suffix == ".ckpt":
        assert len(data) > 1000, path


def declared_outputs(repo: Path) -> list[Path]:
    from dvc.repo import Repo

    with Repo(str(repo)) as r:
        return sorted({Path(o.fs_path) for s in r.index.stages for o in s.outs})


@pytest.fixture(scope="module")
def pipeline_repo(tmp_path_factory):
    repo = tmp_path_factory.mktemp("pipeline") / "repo"
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    for f in files:
        if (ROOT / f).is_file():
            (repo / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, repo / f)
    params = repo / "params.yaml"
    text = params.read_text().replace("scale: demo ", "scale: test ")
    params.write_text(text.replace("workers: 2 ", "workers: 1 "))
    git = ["git", "-c", "user.email=ci@mlnav", "-c", "user.name=ci"]
    run(["git", "init", "-q"], repo)
    run([*git, "add", "-A"], repo)
    run([*git, "commit", "-qm", "copy"], repo)
    out = run([str(BIN / "dvc"), "repro"], repo)
    return repo, out


def test_pipeline_outputs_exist_and_are_well_formed(pipeline_repo):
    repo, out = pipeline_repo
    outs = declared_outputs(repo)
    assert len(outs) > 30  # 6 runs x 3 + 4 models x 5 + dataset, refiner, reports, onnx
    # The copy has no ../shared DEM: Table III's runs record their windows as skipped.
    skipped = {
        p.parent
        for p in (repo / "reports" / "eval_real").glob("*/aggregate.json")
        if json.loads(p.read_text())["skipped"] and json.loads(p.read_text())["trials"] == 0
    }
    params = yaml.safe_load((repo / "params.yaml").read_text())
    assert len(skipped) == len(params["variants_real_classic"] + params["variants_real_learned"])
    for path in outs:
        if path.parent in skipped:
            assert path.exists(), f"declared output {path} missing"
            continue
        check_file(path)
    assert "report: reports/index.html" in out
    results = (repo / "reports" / "results.md").read_text()
    assert "Table III (real terrain) was not run: skipped: ../shared/" in results
    for variant in params["variants_classic"] + params["variants_learned"]:
        assert f"({variant})" in results
    agg = json.loads((repo / "reports/eval/mlnav_dagger/aggregate.json").read_text())
    assert agg["all"]["safety_violations"] == 0


def test_the_report_publishes_its_blocks_into_the_copy_only(pipeline_repo):
    """The generated blocks name the scale; every block the copy's README.md and docs/*.md
    mark holds them; this checkout's documents are not touched (the run is on a copy)."""
    from mlnav.report.publish import find_blocks

    repo, _ = pipeline_repo
    blocks = repo / "reports" / "blocks"
    for name in ("headline", "table1", "targets", "table2"):
        assert "Scale **test**" in (blocks / f"{name}.md").read_text(), name
    for doc in [repo / "README.md", *sorted((repo / "docs").glob("*.md"))]:
        text = doc.read_text() if doc.is_file() else ""
        for name in find_blocks(text, str(doc)):
            if (blocks / f"{name}.md").is_file():
                assert (blocks / f"{name}.md").read_text().strip() in text, (doc, name)
        if doc.is_file():
            mine = ROOT / doc.relative_to(repo)
            assert "Scale **test**" not in (mine.read_text() if mine.is_file() else "")


def test_second_repro_does_nothing_and_a_model_change_reruns_only_its_dependents(pipeline_repo):
    repo, _ = pipeline_repo
    dvc = str(BIN / "dvc")
    out = run([dvc, "repro"], repo)
    assert "Running stage" not in out
    (repo / "conf/model/segnet.yaml").write_text(
        (repo / "conf/model/segnet.yaml").read_text() + "\n# touched\n"
    )
    status = json.loads(run([dvc, "status", "--json"], repo))
    assert set(status) == {"train@segnet"}, status  # the one stage that reads the file
    out = run([dvc, "repro"], repo)
    ran = {line.split("'")[1] for line in out.splitlines() if line.startswith("Running stage")}
    # segnet retrains (resuming its finished run); downstream stages rerun only if its
    # checkpoint changed; nothing else runs
    assert "train@segnet" in ran and ran <= {"train@segnet", "compare", "report"}, ran


def test_metrics_plots_and_offline_remote(pipeline_repo):
    repo, _ = pipeline_repo
    dvc = str(BIN / "dvc")
    metrics = json.loads(run([dvc, "metrics", "show", "--json"], repo))
    blob = json.dumps(metrics)
    assert "val_acc_pixel" in blob and "ace_checks_per_cycle" in blob
    run([dvc, "plots", "show", "-o", "plots_out"], repo)
    assert (repo / "plots_out" / "index.html").stat().st_size > 1000
    run([dvc, "push"], repo)
    assert any((repo / "dvc-storage").rglob("*"))
    onnx = repo / "models" / "heuristic.onnx"
    onnx.unlink()
    shutil.rmtree(repo / ".dvc" / "cache")
    run([dvc, "pull"], repo)
    check_file(onnx)
