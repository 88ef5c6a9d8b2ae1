"""The real-terrain suite (``conf/terrain/real.yaml``): windows of real DEMs, each a test terrain.

Each window names a file, a window of it (``crop`` in m from the file's south-west corner, or
``window`` in its CRS), the Golombek rock abundance ``k`` overlaid on it (a metre-scale DEM
carries no rocks), its number of start/goal pairs (or explicit ``pairs``) and its ``seed``
(rock draw and pairs). A window is loaded as a ``terrain=dem`` config
(:func:`mlnav.terrain.dem.load_dem_truth`), and its results are of class ``dem:<name>``.
Real DEMs are never in a training dataset: the suite is a held-out test of synthetic-to-real
transfer.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mlnav.grid import Grid
from mlnav.terrain.dem import DemError, dem_summary, load_dem_truth

# A window name becomes part of trial ids, which are file names.
_NAME = re.compile(r"[A-Za-z0-9_]+")


def suite_windows(suite: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The windows of a real-terrain suite config, checked: a list of mappings with a unique
    ``name`` (letters, digits, ``_``), a ``path``, an integer ``seed`` and ``n_pairs >= 1``
    unless explicit ``pairs`` are given. The files are checked by :func:`load_window_truth`."""
    windows = suite.get("windows")
    if not windows:
        raise DemError(
            "terrain=real lists no windows; add terrain.windows: [{name, path, crop, k, "
            "n_pairs, seed}, ...] (conf/terrain/real.yaml)"
        )
    seen: set[str] = set()
    out = []
    for i, window in enumerate(windows):
        where = f"terrain.windows[{i}]"
        missing = [k for k in ("name", "path", "seed") if window.get(k) is None]
        if missing:
            raise DemError(
                f"{where} has no {', '.join(missing)}; give each window name, path, seed"
            )
        name = str(window["name"])
        if not _NAME.fullmatch(name) or name in seen:
            raise DemError(
                f"{where}.name {name!r} must be unique and of letters, digits and _ (it names "
                "the window's trials and its terrain class dem:<name>); rename it"
            )
        seen.add(name)
        if not window.get("pairs") and int(window.get("n_pairs") or 0) < 1:
            raise DemError(
                f"{where} ({name}) has n_pairs={window.get('n_pairs')!r}; give n_pairs >= 1 or "
                "explicit pairs: [[sx, sy, spsi, gx, gy], ...]"
            )
        out.append(dict(window))
    return out


def window_terrain(suite: Mapping[str, Any], index: int) -> dict[str, Any]:
    """Window ``index`` of the suite as a ``terrain=dem`` config (``conf/terrain/dem.yaml``
    keys), its rocks drawn from the window's seed."""
    window = suite_windows(suite)[index]
    return {
        "name": "dem",
        "path": window["path"],
        "resolution": window.get("resolution"),
        "nodata": window.get("nodata"),
        "crop": window.get("crop"),
        "window": window.get("window"),
        "target_resolution": suite["target_resolution"],
        "max_cells": suite["max_cells"],
        "rocks": {"k": window.get("k")},
        "rock_seed": int(window["seed"]),
    }


def missing_windows(suite: Mapping[str, Any]) -> list[dict[str, str]]:
    """The windows whose file does not exist, each as a skip record: ``window``,
    ``terrain_class`` (``dem:<name>``), ``path`` and ``reason`` ("skipped: <path> not found").
    The evaluation's ``eval.skip_missing_terrain=true`` drops them and keeps the records; by
    default a missing file is an error (:func:`load_window_truth`)."""
    return [
        {
            "window": str(w["name"]),
            "terrain_class": f"dem:{w['name']}",
            "path": str(w["path"]),
            "reason": f"skipped: {w['path']} not found",
        }
        for w in suite_windows(suite)
        if not Path(str(w["path"])).is_file()
    ]


def load_window_truth(suite: Mapping[str, Any], index: int) -> tuple[Grid, dict[str, Any]]:
    """The ground truth of window ``index`` and its results summary (class ``dem:<name>``).

    Raises:
        DemError: naming ``terrain.windows[index]``: a missing file, or anything
            :func:`load_dem_truth` refuses (a window off the DEM, no-data cells, ...).
    """
    name = suite_windows(suite)[index]["name"]
    terrain = window_terrain(suite, index)
    where = f"terrain.windows[{index}]"
    if not Path(str(terrain["path"])).is_file():
        raise DemError(
            f"{where}.path {terrain['path']} ({name}) does not exist; fix {where}.path in "
            f"conf/terrain/real.yaml (a relative path resolves from the directory the command "
            f"runs in, {Path.cwd()}) or pass an absolute one"
        )
    try:
        grid = load_dem_truth(terrain)
    except DemError as err:
        # The fix names the window's own keys, not those of a terrain=dem config.
        fix = re.sub(r"terrain\.(crop|window)\b", rf"{where}.\1", str(err))
        raise DemError(f"{where} ({name}): {fix}") from err
    return grid, {**dem_summary(terrain), "terrain_class": f"dem:{name}"}
