"""Config plumbing shared by every stage: plain dicts from Hydra configs, unknown-key checks."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any


def as_dict(cfg: Any, section: str) -> dict[str, Any]:
    """A plain, resolved ``dict`` from a DictConfig or mapping (``section`` names it in errors)."""
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, DictConfig):
        return dict(OmegaConf.to_container(cfg, resolve=True))  # type: ignore[arg-type]
    if not isinstance(cfg, Mapping):
        raise ValueError(f"{section} config must be a mapping, got {type(cfg).__name__}")
    return dict(cfg)


def check_keys(cfg: Mapping[str, Any], valid: Iterable[str], section: str) -> None:
    """Raise a ValueError naming every unknown key of ``cfg`` and listing the valid ones.

    ``_target_`` (Hydra instantiation) is always allowed.
    """
    valid = set(valid)
    unknown = sorted(str(k) for k in cfg if k not in valid and k != "_target_")
    if unknown:
        raise ValueError(
            f"unknown key(s) {', '.join(f'{section}.{u}' for u in unknown)}; "
            f"valid keys: {', '.join(sorted(valid))}"
        )


RUN_MARKER = ".mlnav-run.json"
CONFIG_CHANGE_POLICIES = ("error", "restart")


def fingerprint(obj: Any) -> str:
    """Short stable hash of a JSON-able value (configs: what decides a stage's output)."""
    import hashlib
    import json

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
    import json
    import shutil
    from pathlib import Path

    from mlnav.io import write_atomic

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
    from pathlib import Path

    (Path(out_dir) / RUN_MARKER).unlink(missing_ok=True)


def source_hash(*parts: str) -> str:
    """Hash of the Python sources under ``parts`` of the ``mlnav`` package (sub-packages or
    modules, e.g. ``"ace", "grid.py"``; none: all of it). Resumed work must come from the same
    code: a rerun after a change to the code that made it starts over instead of mixing."""
    import hashlib
    from pathlib import Path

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
