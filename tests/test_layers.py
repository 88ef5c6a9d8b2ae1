"""The library's layering is enforced: `lint-imports` keeps every contract of pyproject.toml's
``[tool.importlinter]``.

    report > sim > planner | models > data > perception > ace > terrain > core

A layer imports only layers below it; the planner and the models are independent siblings
(the planner reads the heuristic through ``mlnav.heuristic_contract``); the planner never
imports torch, lightning or ``mlnav.models``, and terrain, ACE, perception, the simulator and
the core modules never import torch.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = "from importlinter.cli import lint_imports_command; lint_imports_command()"


def test_import_contracts_are_kept():
    # This checkout's mlnav first on the path, whatever the venv's install points to.
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    done = subprocess.run(
        [sys.executable, "-c", LINT_IMPORTS, "--no-cache", "--no-logo"],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": path},
        capture_output=True,
        text=True,
        timeout=300,
    )
    # On a broken contract its report names each forbidden import, file and line.
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
