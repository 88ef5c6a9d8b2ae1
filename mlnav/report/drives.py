"""Pictures of a closed-loop drive: the driven path on the terrain's shaded relief (synthetic or
DEM) with one cycle's evaluated candidate paths (paper Fig. 4 style), and a video of every
cycle."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mlnav.grid import Grid
from mlnav.planner.planner import Planner
from mlnav.report.pictures import add_scale_bar, save_figure, shaded_relief
from mlnav.sim.closed_loop import TrialResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def busiest_cycle(trial: TrialResult) -> int:
    """The cycle with the most ACE checks (the one worth drawing)."""
    return int(np.argmax([c.ace_checks for c in trial.cycles])) if trial.cycles else 0


def drive_figure(
    trial: TrialResult,
    planner: Planner,
    truth: Grid,
    title: str,
    cycle: int | None = None,
) -> Figure:
    """The matplotlib figure of :func:`plot_drive`: the terrain's shaded relief (elevation
    colours under a hillshade, a colour bar of heights in metres, a metre scale bar), driven
    path, start and goal; beside it one cycle (the busiest by default) zoomed in, its evaluated
    candidate paths coloured by ACE outcome and the chosen path highlighted (paper Fig. 4)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(14, 6.5))
    relief, heights = shaded_relief(truth.height, truth.resolution)
    for a in (ax, zoom):
        a.imshow(relief, origin="lower", extent=truth.extent)
        a.plot(trial.path[:, 0], trial.path[:, 1], color="tab:blue", lw=2, label="driven")
        a.plot(trial.start.x, trial.start.y, "o", color="lime", mec="black", ms=9, label="start")
        a.plot(*trial.goal, "*", color="gold", mec="black", ms=14, label="goal")
        a.set_xlabel("x east (m)")
        a.set_ylabel("y north (m)")
    if trial.cycles:
        k = busiest_cycle(trial) if cycle is None else cycle
        c = trial.cycles[k]
        tree = planner.tree
        world = c.poses_world
        for o in c.search.evaluated:
            ids = c.path_pose_ids(tree, o.path)
            xy = world[ids, :2]
            color = "tab:green" if o.passed else "tab:red"
            zoom.plot(xy[:, 0], xy[:, 1], color=color, lw=0.8, alpha=0.6)
        if c.chosen is not None:
            ids = c.path_pose_ids(tree, c.chosen)
            zoom.plot(world[ids, 0], world[ids, 1], color="cyan", lw=3, label="chosen")
        zoom.plot([], [], color="tab:red", label="evaluated, ACE failed")
        zoom.plot([], [], color="tab:green", label="evaluated, ACE passed")
        zoom.set_xlim(c.pose.x - 8, c.pose.x + 8)
        zoom.set_ylim(c.pose.y - 8, c.pose.y + 8)
        zoom.set_title(
            f"cycle {k}: {c.search.paths_evaluated} paths evaluated, {c.ace_checks} ACE checks",
            fontsize=9,
        )
        zoom.legend(loc="lower right", fontsize=7)
    for a in (ax, zoom):
        add_scale_bar(a)
    # Both panels share the colours; the bar sits at the figure's right edge.
    cax = make_axes_locatable(zoom).append_axes("right", size="3%", pad=0.1)
    bar = fig.colorbar(heights, cax=cax, label="height (m)")
    bar.formatter.set_useOffset(False)  # a DEM's heights (e.g. -4450 m) as they are
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def plot_drive(
    trial: TrialResult,
    planner: Planner,
    truth: Grid,
    title: str,
    path: str | Path,
    cycle: int | None = None,
) -> Path:
    """Save :func:`drive_figure` (a PNG at ``path``)."""
    return save_figure(drive_figure(trial, planner, truth, title, cycle), path)


def write_video(
    trial: TrialResult, planner: Planner, truth: Grid, path: str | Path, fps: int = 4
) -> Path:
    """MP4 of the drive: one frame per cycle (the shaded relief of :func:`drive_figure`, trail,
    candidates, chosen path)."""
    import cv2

    relief, _ = shaded_relief(truth.height, truth.resolution)
    base = np.round(relief[::-1, :, ::-1] * 255).astype(np.uint8)  # rows north up, BGR
    scale = max(1, 1000 // max(base.shape[:2]))
    base = cv2.resize(base, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    h = base.shape[0]

    def px(xy: np.ndarray) -> np.ndarray:
        r, c = truth.world_to_cell_float(xy[:, 0], xy[:, 1])
        return np.stack([c * scale, h - r * scale], axis=1).astype(np.int32)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.mp4")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (base.shape[1], h))
    tree = planner.tree
    for i, c in enumerate(trial.cycles):
        frame = base.copy()
        world = c.poses_world
        for o in c.search.evaluated:
            ids = c.path_pose_ids(tree, o.path)
            color = (0, 160, 0) if o.passed else (0, 0, 200)
            cv2.polylines(frame, [px(world[ids, :2])], False, color, 1)
        if c.chosen is not None:
            ids = c.path_pose_ids(tree, c.chosen)
            cv2.polylines(frame, [px(world[ids, :2])], False, (255, 255, 0), 2)
        trail = np.array([cc.pose.as_array() for cc in trial.cycles[: i + 1]])
        cv2.polylines(frame, [px(trail[:, :2])], False, (255, 120, 0), 2)
        cv2.circle(frame, tuple(px(np.array([trial.goal]))[0].tolist()), 6, (0, 215, 255), -1)
        writer.write(frame)
    writer.release()
    tmp.replace(path)
    return path
