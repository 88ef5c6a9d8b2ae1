"""Run bookkeeping shared by every stage: a run's folder belongs to one configuration
(:func:`claim_run_dir`), identified by the :func:`fingerprint` of what decides its output,
including the :func:`source_hash` of the code that computes it; artifacts record the
:func:`code_version` (git commit) that wrote them. Atomic writes are :mod:`mlnav.io`'s."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

from mlnav.io import write_atomic

RUN_MARKER = ".mlnav-run.json"
CONFIG_CHANGE_POLICIES = ("error", "restart")


def fingerprint(obj: Any) -> str:
    """Short stable hash of a JSON-able value (configs: what decides a stage's output)."""
    blob = json.dumps(obj, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def claim_run_dir(
    out_dir: Any, fingerprint: str, on_config_change: str = "error", *, key: str
) -> bool:
    """Make ``out_dir`` the home of the run whose config hashes to ``fingerprint``.

    Returns True when the folder already holds work of this config (the caller resumes it).
    Work of another config is never mixed in: ``on_config_change="error"`` refuses it with a
    ValueError naming the fix; ``"restart"`` (what ``dvc repro`` passes: the stage reruns
    because its config changed) deletes the folder's contents first. An empty or new folder is
    claimed by writing the marker file ``.mlnav-run.json``. ``key`` is the override that sets
    the policy for the calling stage (e.g. ``eval.on_config_change``): errors name it.
    """
    if on_config_change not in CONFIG_CHANGE_POLICIES:
        raise ValueError(
            f"{key}={on_config_change!r} unknown; use one of {', '.join(CONFIG_CHANGE_POLICIES)}"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    marker = out / RUN_MARKER
    old = json.loads(marker.read_text()).get("fingerprint") if marker.is_file() else None
    if old == fingerprint:
        return True
    if old is not None or any(p.name != RUN_MARKER for p in out.iterdir()):
        if on_config_change == "error":
            raise ValueError(
                f"{out} holds the output of another configuration (fingerprint {old}, now "
                f"{fingerprint}); delete it, choose another output folder, or pass "
                f"{key}=restart to discard it"
            )
        for p in out.iterdir():
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
    write_atomic(marker, json.dumps({"fingerprint": fingerprint}))
    return False


def release_run_dir(out_dir: Any) -> None:
    """Undo :func:`claim_run_dir` for a run that stored no work (it failed before its first
    result): the folder is left unclaimed, so the fixed rerun, whose config differs, is not
    refused. The caller removes its own empty sub-folders first."""
    (Path(out_dir) / RUN_MARKER).unlink(missing_ok=True)


def source_hash(*parts: str) -> str:
    """Hash of the Python sources under ``parts`` of the ``mlnav`` package (sub-packages or
    modules, e.g. ``"ace", "grid.py"``; none: all of it). Resumed work must come from the same
    code: a rerun after a change to the code that made it starts over instead of mixing."""
    key = tuple(sorted(parts))
    if key not in _SOURCE_HASH:
        h = hashlib.sha256()
        root = Path(__file__).resolve().parent
        tops = [root / p for p in key] if key else [root]
        files = sorted({f for t in tops for f in ([t] if t.is_file() else t.rglob("*.py"))})
        for f in files:
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
        _SOURCE_HASH[key] = h.hexdigest()[:16]
    return _SOURCE_HASH[key]


_SOURCE_HASH: dict[tuple[str, ...], str] = {}


def code_version(root: Path | None = None) -> str:
    """Git commit of the code that produced an artifact ("unknown" outside a checkout), with
    "-dirty" when a tracked file differs from it. ``params.yaml`` does not count: it holds the
    pipeline's parameters (``make full`` sets them), which dvc.lock records per stage.
    ``root``: the checkout (default: this code's)."""
    root = Path(__file__).resolve().parent.parent if root is None else root
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":!params.yaml"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if not sha:
        return "unknown"
    return sha + ("-dirty" if dirty else "")
