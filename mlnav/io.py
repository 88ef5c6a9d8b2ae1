"""Files: outputs written so that a killed run never leaves a half-written file under a final
name (text, bytes or JSON), and the content hash of an input file (what a run's fingerprint
records)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write ``path`` through a temporary file in its folder, then rename (creates folders).

    The rename is atomic on one filesystem: readers see the old file or the whole new one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    if isinstance(data, bytes):
        tmp.write_bytes(data)
    else:
        tmp.write_text(data, encoding="utf-8")
    tmp.replace(path)
    return path


def write_json_atomic(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented, key-sorted JSON through :func:`write_atomic` (numpy scalars
    and arrays become numbers and lists)."""
    write_atomic(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default))


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serializable: {type(o)}")


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of the file's bytes."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
