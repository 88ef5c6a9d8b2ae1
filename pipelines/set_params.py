"""Set top-level keys of params.yaml in place, its comments kept: what `make full` runs before
`dvc repro`.

    python -m pipelines.set_params scale=full 'variants_classic=[baseline,oracle_dagger]'

`dvc exp run -S` sets the same keys, but it deletes the outputs of a stage that never
finished (the dataset's shards, a training's last.ckpt, finished trials) before it runs the
stage again, so a killed experiment restarts from nothing; `dvc repro` keeps them (`persist`)
and resumes. Each key must already be in the file, on one line; a value is a scalar or a
flat list.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import yaml

from mlnav.io import write_atomic

PARAMS = Path("params.yaml")


def set_params(path: Path, assignments: list[str]) -> list[str]:
    """Rewrite ``path`` with each ``key=value`` of ``assignments``; returns the lines set.
    Nothing is written unless every assignment is valid."""
    lines = path.read_text().splitlines()
    done = []
    for item in assignments:
        key, sep, value = item.partition("=")
        if not sep or not re.fullmatch(r"[A-Za-z_]\w*", key):
            raise ValueError(f"{item!r}: write key=value, e.g. scale=full")
        parsed = yaml.safe_load(value)
        if isinstance(parsed, list):
            if any(isinstance(v, (list, dict)) for v in parsed):
                raise ValueError(f"{key}: a flat list, e.g. {key}=[a,b]")
            text = "[" + ", ".join(str(v) for v in parsed) + "]"
        elif isinstance(parsed, dict) or parsed is None:
            raise ValueError(f"{key}={value!r}: a scalar or a flat list")
        else:
            text = str(value)
        at = [i for i, line in enumerate(lines) if re.match(rf"{key}\s*:", line)]
        if len(at) != 1:
            raise ValueError(f"{key}: not a top-level key of {path}; keys: {_keys(lines)}")
        i = at[0]
        if i + 1 < len(lines) and lines[i + 1].startswith((" ", "\t", "-")):
            raise ValueError(f"{key} spans several lines of {path}; write it on one line")
        m = re.match(rf"({key}\s*:\s*)(.*?)(\s+#.*)?$", lines[i])
        lines[i] = m.group(1) + text + (m.group(3) or "")
        done.append(lines[i])
    out = "\n".join(lines) + "\n"
    yaml.safe_load(out)  # still YAML
    write_atomic(path, out)  # a kill mid-write leaves the old file, never half of it
    return done


def _keys(lines: list[str]) -> str:
    return ", ".join(m.group(1) for x in lines if (m := re.match(r"([A-Za-z_]\w*)\s*:", x)))


def main(argv: list[str]) -> int:
    try:
        for line in set_params(PARAMS, argv):
            print(f"params.yaml: {line}")
    except ValueError as e:
        print(f"pipelines.set_params: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
