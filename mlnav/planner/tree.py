"""ENav's tree of candidate paths (docs/concepts.md, The planner), precomputed once in the rover
frame.

A path is a turn in place followed by ``len(layers)`` constant-curvature arcs: the rover
cannot steer while driving, so each arc keeps one curvature, and the heading at the end of
one arc is the start heading of the next (a continuous pose chain). Default tree: 14 turns ×
11 arcs of 3 m × 11 arcs of 3 m = 1,694 paths, ≈ 6 m ahead (paper §V-C).

Frames and units. Rover frame: x forward, y left, origin under the middle axle at the start
of the cycle; ``psi_rel`` is the heading relative to the rover's, counter-clockwise, wrapped
to [-pi, pi) (docs/concepts.md, Conventions). Metres, radians; curvature in 1/m, left (CCW) > 0.

Choices (each one a config key, documented in ``conf/tree/default.yaml``):

- **Turn set.** ``max_turn_deg: 180`` spreads ``n_turns`` headings evenly over the full circle,
  ``k · 360°/n_turns`` wrapped to (-180°, 180°]: symmetric around 0, 0 included, and for an
  even count 180° is included once (as +180°, a CCW turn). With ``max_turn_deg < 180`` the
  turns are ``linspace(-max, +max, n_turns)``, which needs an odd count to include 0.
- **Curvatures.** Each layer has ``n_curvatures`` (odd, so that 0 = straight is one of them)
  curvatures evenly spaced in [-1/R, +1/R], R = ``min_turn_radius`` (tree-wide, a layer may
  override it).
- **Pose samples along arcs.** Each arc is cut into ``ceil(length / pose_spacing)`` equal
  steps; its poses are the step ends, so the arc's end pose is included and its start pose
  (the previous arc's end, or the end of the turn) is not sampled twice. 3 m at 0.25 m gives
  12 poses, 24 for a 6 m path (docs/concepts.md, The planner).
- **Turn check.** A turn in place sweeps the footprint around the rover's centre, so it is
  checked by poses at the start position at headings every ≤ ``turn_check_step_deg`` along
  the turn: ``ceil(|turn| / step)`` equal steps, their ends included (the final heading) and
  the current pose excluded (the rover is already there). A turn of 0 has no turn poses, so
  paths that turn are longer in poses than those that do not: ``path_pose_index`` is padded
  with -1. The default step, 9°, moves the front wheel centres (≈ 1.59 m from the centre)
  ≈ 0.25 m, the same spacing as along arcs.

Shared prefixes. The tree is stored as nodes: one turn node per turn, one arc node per
(turn, curvature₁, ..., curvatureₗ) prefix. Each node owns a contiguous block of the unique
poses ``poses[node_pose_start : node_pose_start + node_pose_count]``; a path's pose indices
are its nodes' blocks in driving order, so paths sharing a prefix share those indices (the
search caches ACE per unique pose). Paths are numbered lexicographically by (turn index,
curvature index of layer 1, layer 2, ...), turn and curvature indices in ascending order.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from mlnav.config import as_dict, check_keys
from mlnav.grid import Pose, wrap_angle

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
TREE_CONF_DIR = CONF_DIR / "tree"

# Slack when counting equal steps, so that 3.0 m / 0.25 m is 12 steps, not 13.
_COUNT_EPS = 1e-9

_TREE_KEYS = (
    "name",
    "n_turns",
    "max_turn_deg",
    "turn_check_step_deg",
    "pose_spacing",
    "min_turn_radius",
    "layers",
)
_LAYER_KEYS = ("arc_length", "n_curvatures", "min_turn_radius")


class TreeConfigError(ValueError):
    """A path-tree configuration value is missing or impossible."""


@dataclass(frozen=True)
class ArcLayer:
    """One depth of the tree: every node branches into ``n_curvatures`` arcs of ``arc_length``
    metres, curvatures evenly spaced in [-1/min_turn_radius, +1/min_turn_radius] (1/m)."""

    arc_length: float
    n_curvatures: int
    min_turn_radius: float

    @property
    def curvatures(self) -> np.ndarray:
        """(n_curvatures,) curvatures (1/m), ascending, 0 included (the middle one)."""
        if self.n_curvatures == 1:
            return np.zeros(1)
        k_max = 1.0 / self.min_turn_radius
        return np.linspace(-k_max, k_max, self.n_curvatures)


@dataclass(frozen=True)
class TreeSpec:
    """A validated tree configuration (SI units); build with :meth:`from_config`."""

    name: str
    n_turns: int
    max_turn: float  # rad
    turn_check_step: float  # rad
    pose_spacing: float  # m
    layers: tuple[ArcLayer, ...]

    @property
    def turn_angles(self) -> np.ndarray:
        """(n_turns,) signed turn-in-place angles (rad, CCW > 0), ascending, 0 included."""
        n = self.n_turns
        if n == 1:
            return np.zeros(1)
        if self.max_turn >= np.pi - 1e-12:
            a = np.arange(n) * (2.0 * np.pi / n)
            a = np.where(a > np.pi + 1e-9, a - 2.0 * np.pi, a)  # (-pi, pi]: 180° stays CCW
            return np.sort(a)
        return np.linspace(-self.max_turn, self.max_turn, n)

    @property
    def n_paths(self) -> int:
        return self.n_turns * math.prod(layer.n_curvatures for layer in self.layers)

    @staticmethod
    def from_config(cfg: Any) -> TreeSpec:
        """Validate a mapping shaped like ``conf/tree/default.yaml``; errors name key and fix."""
        cfg = as_dict(cfg, "tree")
        _check_keys(cfg, _TREE_KEYS, "tree")
        for key in ("n_turns", "max_turn_deg", "turn_check_step_deg", "pose_spacing", "layers"):
            if key not in cfg:
                raise TreeConfigError(
                    f"tree config is missing key tree.{key}; see conf/tree/default.yaml"
                )
        n_turns = _count("tree.n_turns", cfg["n_turns"])
        max_turn_deg = _positive("tree.max_turn_deg", cfg["max_turn_deg"])
        if max_turn_deg > 180.0:
            raise TreeConfigError(
                f"tree.max_turn_deg must be in (0, 180], got {max_turn_deg}; use 180 for turns "
                "spread over the full circle"
            )
        if max_turn_deg < 180.0 and n_turns % 2 == 0:
            raise TreeConfigError(
                f"tree.n_turns = {n_turns} is even with tree.max_turn_deg = {max_turn_deg} < 180:"
                f" linspace(-{max_turn_deg}, {max_turn_deg}, {n_turns}) has no 0 (no "
                f"straight-ahead turn); use an odd n_turns ({n_turns + 1}) or max_turn_deg: 180"
            )
        step_deg = _positive("tree.turn_check_step_deg", cfg["turn_check_step_deg"])
        spacing = _positive("tree.pose_spacing", cfg["pose_spacing"])
        layers_cfg = cfg["layers"]
        if isinstance(layers_cfg, Mapping) or not isinstance(layers_cfg, list | tuple):
            raise TreeConfigError(
                "tree.layers must be a list of {arc_length, n_curvatures} entries, one per "
                f"depth, got {type(layers_cfg).__name__}; see conf/tree/default.yaml"
            )
        if not layers_cfg:
            raise TreeConfigError("tree.layers is empty; give at least one arc layer")
        tree_radius = cfg.get("min_turn_radius")
        layers = []
        for i, lc in enumerate(layers_cfg):
            where = f"tree.layers[{i}]"
            lc = as_dict(lc, where)
            _check_keys(lc, _LAYER_KEYS, where)
            for key in ("arc_length", "n_curvatures"):
                if key not in lc:
                    raise TreeConfigError(
                        f"{where} is missing key {key}; e.g. {{arc_length: 3.0, n_curvatures: 11}}"
                    )
            length = _positive(f"{where}.arc_length", lc["arc_length"])
            n_curv = _count(f"{where}.n_curvatures", lc["n_curvatures"])
            if n_curv % 2 == 0:
                raise TreeConfigError(
                    f"{where}.n_curvatures = {n_curv} is even: curvatures evenly spaced in "
                    f"[-1/R, 1/R] would have no straight arc; use {n_curv + 1} or {n_curv - 1}"
                )
            if "min_turn_radius" in lc:
                radius = _positive(f"{where}.min_turn_radius", lc["min_turn_radius"])
            elif tree_radius is not None:
                radius = _positive("tree.min_turn_radius", tree_radius)
            elif n_curv == 1:
                radius = math.inf  # straight arcs only: no radius needed
            else:
                raise TreeConfigError(
                    f"{where} has {n_curv} curvatures but no min_turn_radius; set "
                    "tree.min_turn_radius (m) or a per-layer min_turn_radius"
                )
            layers.append(ArcLayer(length, n_curv, radius))
        return TreeSpec(
            name=str(cfg.get("name", "custom")),
            n_turns=n_turns,
            max_turn=math.radians(max_turn_deg),
            turn_check_step=math.radians(step_deg),
            pose_spacing=spacing,
            layers=tuple(layers),
        )


def _check_keys(cfg: Mapping[str, Any], valid: tuple[str, ...], section: str) -> None:
    try:
        check_keys(cfg, valid, section)
    except ValueError as e:
        raise TreeConfigError(str(e)) from None


def _positive(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TreeConfigError(f"{key} must be a number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise TreeConfigError(f"{key} must be a positive, finite number, got {value!r}")
    return v


def _count(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise TreeConfigError(f"{key} must be a whole number ≥ 1, got {value!r}")
    return int(value)


def _n_steps(extent: float, step: float) -> int:
    """Equal steps of at most ``step`` covering ``extent`` (0 for a zero extent)."""
    return int(math.ceil(abs(extent) / step - _COUNT_EPS)) if extent != 0 else 0


def arc_poses(start: np.ndarray, curvature: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Poses after driving ``s`` metres on constant-curvature arcs from ``start``.

    ``start`` (..., 3) as (x, y, psi), ``curvature`` (...) in 1/m (left > 0), ``s`` broadcast
    against them. Uses the chord form x += s·sinc(κs/2)·cos(psi + κs/2), which is exact and
    has no 1/κ singularity at κ = 0. Returns (..., 3) with psi unwrapped (psi + κs).
    """
    start = np.asarray(start, dtype=np.float64)
    curvature = np.asarray(curvature, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    dpsi = curvature * s
    chord = s * np.sinc(dpsi / (2.0 * np.pi))  # np.sinc(x) = sin(pi x) / (pi x)
    mid = start[..., 2] + 0.5 * dpsi
    return np.stack(
        [
            start[..., 0] + chord * np.cos(mid),
            start[..., 1] + chord * np.sin(mid),
            start[..., 2] + dpsi,
        ],
        axis=-1,
    )


def rover_to_world(rover_poses: np.ndarray, pose: Pose) -> np.ndarray:
    """(K, 3) rover-frame poses → world poses for a rover at ``pose``; psi wrapped."""
    p = np.asarray(rover_poses, dtype=np.float64)
    c, s = math.cos(pose.psi), math.sin(pose.psi)
    out = np.empty(p.shape, dtype=np.float64)
    x, y = p[..., 0], p[..., 1]
    out[..., 0] = pose.x + c * x - s * y
    out[..., 1] = pose.y + s * x + c * y
    out[..., 2] = wrap_angle(p[..., 2] + pose.psi)
    return out


@dataclass(frozen=True)
class PathCut:
    """The tree's paths as one cycle uses them, cut where they reach the goal
    (:meth:`PathTree.cut_at`): ``path_pose_index`` (P, L) -1 padded, ``n_poses`` (P,),
    ``length`` (P,) driven metres up to the cut, ``end_pose`` (P, 3) rover frame, ``reached``
    (P,) bool — the path was cut (its end pose is the first one inside the goal circle)."""

    path_pose_index: np.ndarray
    n_poses: np.ndarray
    length: np.ndarray
    end_pose: np.ndarray
    reached: np.ndarray

    @property
    def any_reached(self) -> bool:
        return bool(self.reached.any())


class _NodeBuilder:
    """The tree's nodes and their blocks of unique poses, appended depth by depth (the node
    arrays of :class:`PathTree`, as lists)."""

    def __init__(self) -> None:
        self.blocks: list[np.ndarray] = []  # unwrapped poses, node order
        self.dist_blocks: list[np.ndarray] = []
        self.layer: list[int] = []
        self.parent: list[int] = []
        self.start: list[int] = []
        self.count: list[int] = []
        self.turn: list[float] = []
        self.curvature: list[float] = []
        self.length: list[float] = []
        self.start_pose: list[np.ndarray] = []
        self.n_poses = 0
        self.n_nodes = 0

    def add_turns(self, turns: np.ndarray, step: float) -> np.ndarray:
        """One node per turn: poses at the start position, headings every <= ``step`` (rad).
        Returns the (n_turns, 3) end pose of each."""
        turn_end = np.zeros((len(turns), 3))
        for t, a in enumerate(turns):
            n = _n_steps(a, step)
            psi = a * np.arange(1, n + 1) / max(n, 1)
            self.blocks.append(np.stack([np.zeros(n), np.zeros(n), psi], axis=-1))
            self.dist_blocks.append(np.zeros(n))
            self.layer.append(0)
            self.parent.append(-1)
            self.start.append(self.n_poses)
            self.count.append(n)
            self.turn.append(a)
            self.curvature.append(0.0)
            self.length.append(0.0)
            self.start_pose.append(np.zeros(3))
            turn_end[t, 2] = a
            self.n_poses += n
        self.n_nodes += len(turns)
        return turn_end

    def add_arcs(
        self,
        depth: int,
        layer: ArcLayer,
        spacing: float,
        prev_end: np.ndarray,
        prev_dist: np.ndarray,
        prev_first: int,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The nodes of arc layer ``depth``: every curvature after every node of the previous
        depth (end poses ``prev_end`` (N, 3), driven metres ``prev_dist`` (N,), first node
        index ``prev_first``). Returns this depth's end poses and driven metres."""
        kappas = layer.curvatures
        n_prev, n_c = len(prev_end), len(kappas)
        n_s = _n_steps(layer.arc_length, spacing)
        s = layer.arc_length * np.arange(1, n_s + 1) / n_s  # (n_s,)
        starts = np.repeat(prev_end, n_c, axis=0)  # (n_prev·n_c, 3)
        kap = np.tile(kappas, n_prev)
        pts = arc_poses(starts[:, None, :], kap[:, None], s[None, :])  # (N, n_s, 3)
        n_new = n_prev * n_c
        self.blocks.append(pts.reshape(-1, 3))
        dist = np.repeat(prev_dist, n_c)
        self.dist_blocks.append((dist[:, None] + s[None, :]).reshape(-1))
        self.layer.extend([depth] * n_new)
        self.parent.extend((prev_first + np.repeat(np.arange(n_prev), n_c)).tolist())
        self.start.extend((self.n_poses + n_s * np.arange(n_new)).tolist())
        self.count.extend([n_s] * n_new)
        self.turn.extend([0.0] * n_new)
        self.curvature.extend(kap.tolist())
        self.length.extend([layer.arc_length] * n_new)
        self.start_pose.extend(starts)
        self.n_poses += n_new * n_s
        self.n_nodes += n_new
        return pts[:, -1, :], dist + layer.arc_length


def _concatenated_blocks(block_start: np.ndarray, counts: np.ndarray, width: int) -> np.ndarray:
    """(P, width) int32: row p concatenates the index ranges ``block_start[p, d] +
    range(counts[p, d])`` over d in order, -1 padded (a path's pose indices, node by node)."""
    P, depths = counts.shape
    index = np.full((P, width), -1, dtype=np.int32)
    col = np.zeros(P, dtype=np.int64)
    for d in range(depths):
        w = int(counts[:, d].max()) if P else 0
        if w == 0:
            continue
        offs = np.arange(w)
        valid = offs[None, :] < counts[:, d][:, None]
        ids = block_start[:, d][:, None] + offs[None, :]
        rows, k = np.nonzero(valid)
        index[rows, col[rows] + k] = ids[rows, k]
        col += counts[:, d]
    return index


class PathTree:
    """The precomputed ENav tree (rover frame). See the module docstring for the layout.

    Per unique pose (U): ``poses`` (U, 3) float64 (x, y, psi_rel); ``segment_of_pose`` (U,)
    int32 node owning it; ``pose_distance`` (U,) float64 driven metres from the start of
    driving (0 for turn poses).

    Per path (P): ``path_pose_index`` (P, L) int32 indices into ``poses`` in driving order,
    -1 padded; ``n_poses`` (P,) int32; ``n_turn_poses`` (P,) int32 leading turn poses;
    ``turn_angle`` (P,) rad; ``curvatures`` (P, n_layers) 1/m; ``arc_lengths`` (P, n_layers) m;
    ``length`` (P,) driven metres (turn excluded); ``end_pose`` (P, 3); ``path_nodes``
    (P, 1 + n_layers) int32 node per depth (0 = turn).

    Per node (N): ``node_layer`` (0 = turn, l = arc layer l), ``node_parent`` (-1 for turns),
    ``node_pose_start``, ``node_pose_count`` (int32); ``node_turn`` (rad, turn nodes),
    ``node_curvature`` (1/m), ``node_length`` (m), ``node_start_pose`` (N, 3): the pose where
    the node begins (psi unwrapped).

    All arrays are read-only: trees are cached by :func:`load_tree` and shared.
    """

    def __init__(self, spec: TreeSpec):
        self.spec = spec
        self._build_nodes(spec)
        self._build_paths(spec)
        for value in vars(self).values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    def _build_nodes(self, spec: TreeSpec) -> None:
        """Nodes and their unique poses, depth by depth (vectorized within a depth)."""
        nodes = _NodeBuilder()
        prev_end = nodes.add_turns(spec.turn_angles, spec.turn_check_step)
        prev_dist = np.zeros(len(prev_end))
        prev_first = 0  # node index of the previous depth's first node
        for li, layer in enumerate(spec.layers, start=1):
            first = nodes.n_nodes
            prev_end, prev_dist = nodes.add_arcs(
                li, layer, spec.pose_spacing, prev_end, prev_dist, prev_first
            )
            prev_first = first

        poses = np.concatenate(nodes.blocks, axis=0)
        poses[:, 2] = wrap_angle(poses[:, 2])
        self.poses = poses
        self.pose_distance = np.concatenate(nodes.dist_blocks)
        self.node_layer = np.asarray(nodes.layer, np.int32)
        self.node_parent = np.asarray(nodes.parent, np.int32)
        self.node_pose_start = np.asarray(nodes.start, np.int32)
        self.node_pose_count = np.asarray(nodes.count, np.int32)
        self.node_turn = np.asarray(nodes.turn, np.float64)
        self.node_curvature = np.asarray(nodes.curvature, np.float64)
        self.node_length = np.asarray(nodes.length, np.float64)
        self.node_start_pose = np.asarray(nodes.start_pose, np.float64).reshape(-1, 3)
        self.segment_of_pose = np.repeat(
            np.arange(nodes.n_nodes, dtype=np.int32), self.node_pose_count
        )

    def _build_paths(self, spec: TreeSpec) -> None:
        """Paths, lexicographic (turn, c1, ..., cL): the node of depth d is p // (paths below
        a node of depth d), offset by the first node of that depth."""
        n_layers = len(spec.layers)
        P = spec.n_paths
        p = np.arange(P)
        branch = [layer.n_curvatures for layer in spec.layers]
        below = [math.prod(branch[d:]) for d in range(n_layers + 1)]  # below[d]: paths/node
        nodes_at_depth = [spec.n_turns * math.prod(branch[:d]) for d in range(n_layers + 1)]
        first_node = np.concatenate([[0], np.cumsum(nodes_at_depth)[:-1]])
        path_nodes = np.stack(
            [first_node[d] + p // below[d] for d in range(n_layers + 1)], axis=1
        ).astype(np.int32)
        self.path_nodes = path_nodes
        counts = self.node_pose_count[path_nodes]  # (P, 1 + n_layers)
        self.n_turn_poses = counts[:, 0].astype(np.int32)
        self.n_poses = counts.sum(axis=1).astype(np.int32)
        self.path_pose_index = _concatenated_blocks(
            self.node_pose_start[path_nodes], counts, int(self.n_poses.max())
        )

        self.turn_angle = self.node_turn[path_nodes[:, 0]]
        self.curvatures = self.node_curvature[path_nodes[:, 1:]]
        self.arc_lengths = self.node_length[path_nodes[:, 1:]]
        self.length = self.arc_lengths.sum(axis=1)
        end_node = path_nodes[:, -1]
        last = self.node_pose_start[end_node] + self.node_pose_count[end_node] - 1
        self.end_pose = self.poses[last]
        self._cum_length = np.concatenate(
            [np.zeros((P, 1)), np.cumsum(self.arc_lengths, axis=1)], axis=1
        )

    # --- construction -----------------------------------------------------------------
    @classmethod
    def from_config(cls, cfg: Any) -> PathTree:
        """Build from a mapping / DictConfig shaped like ``conf/tree/default.yaml``."""
        return cls(TreeSpec.from_config(cfg))

    # --- sizes ------------------------------------------------------------------------
    @property
    def n_paths(self) -> int:
        return len(self.path_pose_index)

    @property
    def n_unique_poses(self) -> int:
        return len(self.poses)

    @property
    def n_nodes(self) -> int:
        return len(self.node_layer)

    @property
    def n_layers(self) -> int:
        return len(self.spec.layers)

    @property
    def straight_path(self) -> int:
        """Index of the path with no turn and only straight arcs (straight ahead, along +x)."""
        straight = (self.turn_angle == 0) & np.all(self.curvatures == 0, axis=1)
        return int(np.flatnonzero(straight)[0])

    def __len__(self) -> int:
        return self.n_paths

    def __repr__(self) -> str:
        return (
            f"PathTree({self.spec.name!r}: {self.n_paths} paths, {self.n_unique_poses} unique "
            f"poses, ≤ {self.path_pose_index.shape[1]} poses/path)"
        )

    # --- geometry ---------------------------------------------------------------------
    def to_world(self, pose: Pose, rover_poses: np.ndarray | None = None) -> np.ndarray:
        """World poses (U, 3) of every unique pose for a rover at ``pose``: one rotate +
        translate, psi wrapped to [-pi, pi). ``rover_poses`` (K, 3) transforms those instead
        (e.g. a :meth:`prefix` or ``end_pose``)."""
        return rover_to_world(self.poses if rover_poses is None else rover_poses, pose)

    def pose_along(self, path: int, distance_m: np.ndarray | float) -> np.ndarray:
        """Exact rover-frame pose(s) (..., 3) after driving ``distance_m`` along ``path`` (after
        its turn), clipped to [0, length]; psi wrapped."""
        s = np.clip(np.asarray(distance_m, dtype=np.float64), 0.0, self.length[path])
        cum = self._cum_length[path]
        # Arc holding s: the last one starting at or before s (s = arc end stays on that arc).
        arc = np.clip(np.searchsorted(cum, s, side="left") - 1, 0, self.n_layers - 1)
        nodes = self.path_nodes[path, 1:][arc]
        out = arc_poses(self.node_start_pose[nodes], self.node_curvature[nodes], s - cum[arc])
        out[..., 2] = wrap_angle(out[..., 2])
        return out

    def cut_at(self, inside: np.ndarray | None = None) -> PathCut:
        """The paths cut after their first driving pose with ``inside`` (U,) bool set, e.g. the
        poses within the goal circle: the drive ends there, so nothing beyond it is costed,
        checked or executed. A path with no such pose is kept whole (``reached`` False).
        Turn poses never cut (they stand on the rover's own position). When no path reaches
        (or ``inside`` is None), the tree's own read-only arrays are returned (no copy)."""
        P = self.n_paths
        if inside is not None:
            inside = np.asarray(inside, dtype=bool)
            if inside.shape != (self.n_unique_poses,):
                raise ValueError(
                    f"inside must be (U,) = ({self.n_unique_poses},) bool, got {inside.shape}"
                )
            inside = inside & (self.pose_distance > 0)
        if inside is None or not inside.any():
            return PathCut(
                self.path_pose_index, self.n_poses, self.length, self.end_pose, np.zeros(P, bool)
            )
        ppi = self.path_pose_index
        hit = (ppi >= 0) & inside[np.maximum(ppi, 0)]
        reached = hit.any(axis=1)
        n_keep = np.where(reached, hit.argmax(axis=1) + 1, self.n_poses).astype(np.int32)
        index = np.where(np.arange(ppi.shape[1])[None] < n_keep[:, None], ppi, -1)
        last = index[np.arange(P), n_keep - 1]
        return PathCut(
            index.astype(np.int32),
            n_keep,
            np.where(reached, self.pose_distance[last], self.length),
            np.where(reached[:, None], self.poses[last], self.end_pose),
            reached,
        )

    def prefix(self, path: int, distance_m: float) -> np.ndarray:
        """Rover-frame poses (K, 3) of the first ``distance_m`` of driving of ``path``.

        Row 0 is the start of driving (origin, heading = the path's turn), then the tree's
        samples strictly before ``distance_m``, then the exact pose at ``distance_m``
        (clipped to the path's length). E.g. 1 m of the default tree: s = 0, 0.25, 0.5,
        0.75, 1.0 m. The turn in place itself is ``turn_angle[path]``.
        """
        if not distance_m >= 0:
            raise ValueError(f"prefix distance must be ≥ 0 m, got {distance_m!r}")
        d = min(float(distance_m), float(self.length[path]))
        n_t = int(self.n_turn_poses[path])
        ids = self.path_pose_index[path, n_t : self.n_poses[path]]
        s = self.pose_distance[ids]
        s = s[s < d - 1e-9]
        start = np.array([0.0, 0.0, wrap_angle(self.turn_angle[path])])
        return np.concatenate([start[None], self.pose_along(path, np.append(s, d))])


def tree_names() -> list[str]:
    """Names of the tree configs in ``conf/tree/``."""
    return sorted(p.stem for p in TREE_CONF_DIR.glob("*.yaml"))


@lru_cache(maxsize=8)
def load_tree(name: str = "default") -> PathTree:
    """The tree of ``conf/tree/<name>.yaml`` (cached; arrays are read-only)."""
    from omegaconf import OmegaConf

    path = TREE_CONF_DIR / f"{name}.yaml"
    if not path.is_file():
        raise TreeConfigError(
            f"no tree config {name!r} in {TREE_CONF_DIR}; valid names: {', '.join(tree_names())}"
        )
    return PathTree.from_config(OmegaConf.to_container(OmegaConf.load(path), resolve=True))
