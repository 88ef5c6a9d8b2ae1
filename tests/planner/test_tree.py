"""ENav path tree (docs/concepts.md, The planner): counts, pose sampling, continuity, shared
prefixes, frames.

Rover frame: x forward, y left, psi CCW from +x (docs/concepts.md, Conventions). Expected values
are derived by hand in the comment next to each assertion.
"""

import math

import numpy as np
import pytest

from mlnav.grid import Pose, rotate, wrap_angle
from mlnav.planner.tree import (
    PathTree,
    TreeConfigError,
    TreeSpec,
    arc_poses,
    load_tree,
    tree_names,
)

R_QUARTER = 2.0 / math.pi  # radius whose 1 m arc turns exactly 90°

TINY = {
    "name": "tiny",
    "n_turns": 3,  # linspace(-90°, 90°, 3) = -90°, 0, +90°
    "max_turn_deg": 90.0,
    "turn_check_step_deg": 45.0,  # a 90° turn: poses at 45°, 90°
    "pose_spacing": 0.5,  # 1 m arc: poses at s = 0.5, 1.0
    "min_turn_radius": R_QUARTER,
    "layers": [
        {"arc_length": 1.0, "n_curvatures": 3},  # κ = -π/2, 0, +π/2 (1/m)
        {"arc_length": 1.0, "n_curvatures": 1},  # straight only
    ],
}


@pytest.fixture(scope="module")
def tiny():
    return PathTree.from_config(TINY)


@pytest.fixture(scope="module", params=["default", "bt", "dt", "vlt"])
def tree(request):
    return load_tree(request.param)


def driving_ids(tree, p):
    """Unique-pose ids of path p's driving poses (after the turn in place)."""
    return tree.path_pose_index[p, tree.n_turn_poses[p] : tree.n_poses[p]]


def test_tiny_tree_layout(tiny):
    """Top view of the turn-0 subtree (r = 2/π ≈ 0.64 m), pose ids of path 5 in brackets:

        y ↑       · [33] (r, r+1)       path 5 = turn 0, κ = +π/2, then straight:
          |       · [32] (r, r+0.5)     quarter circle to (r, r) heading +y, then 1 m up
          |       · [15] (r, r)
          |    · [14] (r sin45°, r(1 - cos45°)), heading 45°
          o · · · · · · · · → x         path 4 = straight: x = 0.5, 1.0, 1.5, 2.0
          |    ·                        path 3 = κ = -π/2: the mirror image
          |       ·

    Nodes, poses stored in node order (turns, then layer 1, then layer 2):

        turn -90° [0, 1] ─┬─ arc κ=-π/2 [4, 5]   ── straight [22, 23]   path 0
                          ├─ arc κ=0    [6, 7]   ── straight [24, 25]   path 1
                          └─ arc κ=+π/2 [8, 9]   ── straight [26, 27]   path 2
        turn 0 (no poses) ┬─ arc κ=-π/2 [10, 11] ── straight [28, 29]   path 3
                          ├─ ...                                        path 4
                          └─ arc κ=+π/2 [14, 15] ── straight [32, 33]   path 5
        turn +90° [2, 3] ─┴─ ...                                        paths 6-8
    """
    # P = 3 turns · 3 · 1 = 9; U = (2 + 0 + 2) turn poses + 9·2 + 9·2 arc poses = 40
    assert tiny.n_paths == 9
    assert tiny.n_unique_poses == 40
    np.testing.assert_allclose(np.degrees(tiny.turn_angle[[0, 3, 6]]), [-90, 0, 90])
    assert tiny.path_pose_index[5].tolist() == [14, 15, 32, 33, -1, -1]
    assert tiny.path_pose_index[0].tolist() == [0, 1, 4, 5, 22, 23]
    assert tiny.n_poses.tolist() == [6, 6, 6, 4, 4, 4, 6, 6, 6]
    r = R_QUARTER
    c45 = math.cos(math.pi / 4)
    expected = [
        (r * c45, r * (1 - c45), math.pi / 4),
        (r, r, math.pi / 2),
        (r, r + 0.5, math.pi / 2),
        (r, r + 1.0, math.pi / 2),
    ]
    np.testing.assert_allclose(tiny.poses[[14, 15, 32, 33]], expected, atol=1e-12)
    # Turn -90°: poses at the origin at -45°, -90°.
    np.testing.assert_allclose(tiny.poses[[0, 1]], [(0, 0, -math.pi / 4), (0, 0, -math.pi / 2)])
    np.testing.assert_allclose(tiny.end_pose[4], [2.0, 0.0, 0.0], atol=1e-12)
    assert tiny.straight_path == 4


@pytest.mark.parametrize(
    ("name", "n_paths", "shape"),
    [
        ("default", 1694, (14, 11, 11)),  # 14·11·11
        ("bt", 4050, (18, 15, 15)),  # 18·15·15, branching +4 at each depth
        ("dt", 18634, (14, 11, 11, 11)),  # 14·11·11·11, third layer of 11 × 3 m
        ("vlt", 12705, (11, 15, 11, 7)),  # 11·15·11·7
    ],
)
def test_path_counts(name, n_paths, shape):
    tree = load_tree(name)
    assert tree.n_paths == n_paths
    spec = tree.spec
    assert (spec.n_turns, *(layer.n_curvatures for layer in spec.layers)) == shape
    assert len(np.unique(tree.turn_angle)) == shape[0]
    for d, n in enumerate(shape[1:]):
        assert len(np.unique(tree.curvatures[:, d])) == n


@pytest.mark.parametrize(
    ("name", "n_unique"),
    [
        # turn poses: 9° steps, ceil(k·25.71°/9°) = 3, 6, 9, 12, 15, 18 for k = 1..6 on each
        # side, 180°/9° = 20 once, 0 for no turn: 2·63 + 20 = 146.
        # 146 + 14·11 first arcs × 12 poses + 14·11·11 second arcs × 12 = 146 + 1848 + 20328
        ("default", 22322),
        # ceil(k·20°/9°) = 3, 5, 7, 9, 12, 14, 16, 18 (k = 1..8): 2·84 + 20 (180°) = 188;
        # 188 + 18·15·12 + 18·15·15·12 = 188 + 3240 + 48600
        ("bt", 52028),
        # 146 + 12·(154 + 1694 + 18634) = 146 + 245784
        ("dt", 245930),
        # ceil(k·32.73°/9°) = 4, 8, 11, 15, 19 (k = 1..5): 2·57 = 114;
        # 114 + 11·15 × 4 (1 m) + 11·15·11 × 8 (2 m) + 12705 × 12 (3 m) = 114 + 660 + 14520 + 152460
        ("vlt", 167754),
    ],
)
def test_unique_pose_count_by_hand(name, n_unique):
    tree = load_tree(name)
    assert tree.n_unique_poses == n_unique
    # Every unique pose is used by some path, and by no path twice.
    used = tree.path_pose_index[tree.path_pose_index >= 0]
    assert len(np.unique(used)) == n_unique
    for p in (0, tree.n_paths // 2, tree.n_paths - 1):
        ids = tree.path_pose_index[p, : tree.n_poses[p]]
        assert len(np.unique(ids)) == len(ids)


def test_default_paths_have_24_driving_poses_and_padding():
    tree = load_tree("default")
    # 2 arcs × 3 m / 0.25 m = 24 driving poses (docs/concepts.md, The planner) + 0..20 turn poses
    np.testing.assert_array_equal(tree.n_poses - tree.n_turn_poses, 24)
    assert tree.path_pose_index.shape == (1694, 44)  # 24 + 20 for the 180° turn
    col = np.arange(tree.path_pose_index.shape[1])
    valid = col[None, :] < tree.n_poses[:, None]
    assert (tree.path_pose_index[valid] >= 0).all()
    assert (tree.path_pose_index[~valid] == -1).all()
    np.testing.assert_allclose(tree.length, 6.0)


def test_turn_set_is_symmetric_with_straight_ahead(tree):
    turns = tree.spec.turn_angles
    n = tree.spec.n_turns
    assert 0.0 in turns
    # Full circle: step 360°/n, so the set is closed under negation (mod 360°).
    np.testing.assert_allclose(np.diff(turns), 2 * math.pi / n)
    neg = np.sort(wrap_angle(-turns + 1e-9))
    np.testing.assert_allclose(neg, np.sort(wrap_angle(turns + 1e-9)), atol=1e-8)


def test_turn_poses_sweep_at_the_start_position(tree):
    step = tree.spec.turn_check_step
    for p in np.unique(tree.path_nodes[:, 0], return_index=True)[1]:  # one path per turn
        a = tree.turn_angle[p]
        ids = tree.path_pose_index[p, : tree.n_turn_poses[p]]
        if a == 0:
            assert len(ids) == 0
            continue
        psi = np.unwrap(np.concatenate([[0.0], tree.poses[ids, 2]]))
        np.testing.assert_allclose(tree.poses[ids, :2], 0.0)
        np.testing.assert_allclose(psi[-1], a, atol=1e-12)  # ends at the turn's heading
        assert np.all(np.abs(np.diff(psi)) <= step + 1e-12)  # no gap wider than the step
        assert np.all(np.sign(np.diff(psi)) == np.sign(a))  # one direction, no overshoot


def test_pose_spacing_along_arcs(tree):
    for p in (0, tree.straight_path, tree.n_paths - 1):
        ids = driving_ids(tree, p)
        s = tree.pose_distance[ids]
        np.testing.assert_allclose(np.diff(np.concatenate([[0.0], s])), 0.25)
        xy = np.concatenate([[[0.0, 0.0]], tree.poses[ids, :2]])
        chord = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        # chord of a 0.25 m arc at |κ| ≤ 1/3: 6·sin(0.25/6) = 0.24993 m
        np.testing.assert_allclose(chord, 0.25, atol=1e-4)
        assert chord.max() <= 0.25 + 1e-12


def test_arcs_chain_continuously(tree):
    """Each arc starts where the previous one ended, with the same heading."""
    for p in (0, 7, tree.n_paths // 3, tree.n_paths - 1):
        nodes = tree.path_nodes[p]
        expected = np.array([0.0, 0.0, tree.turn_angle[p]])  # end of the turn in place
        for node in nodes[1:]:
            np.testing.assert_allclose(tree.node_start_pose[node][:2], expected[:2], atol=1e-12)
            assert abs(wrap_angle(tree.node_start_pose[node][2] - expected[2])) < 1e-12
            last = tree.node_pose_start[node] + tree.node_pose_count[node] - 1
            expected = tree.poses[last]
        np.testing.assert_allclose(tree.end_pose[p], expected)


def test_arcs_have_constant_curvature(tree):
    """Heading change = κ·s, and every pose lies on the arc's circle."""
    for p in (0, 5, tree.n_paths // 2, tree.n_paths - 1):
        for node in tree.path_nodes[p, 1:]:
            x0, y0, psi0 = tree.node_start_pose[node]
            k = tree.node_curvature[node]
            lo = tree.node_pose_start[node]
            ids = np.arange(lo, lo + tree.node_pose_count[node])
            s = tree.pose_distance[ids] - (tree.pose_distance[ids[-1]] - tree.node_length[node])
            dpsi = wrap_angle(tree.poses[ids, 2] - psi0)
            np.testing.assert_allclose(dpsi, wrap_angle(k * s), atol=1e-12)
            if k != 0:
                cx, cy = x0 - math.sin(psi0) / k, y0 + math.cos(psi0) / k
                rad = np.hypot(tree.poses[ids, 0] - cx, tree.poses[ids, 1] - cy)
                np.testing.assert_allclose(rad, 1 / abs(k), rtol=1e-12)


def test_straight_path_goes_along_plus_x():
    tree = load_tree("default")
    p = tree.straight_path
    assert tree.turn_angle[p] == 0 and tree.n_turn_poses[p] == 0
    s = 0.25 * np.arange(1, 25)
    np.testing.assert_allclose(tree.poses[driving_ids(tree, p)], np.c_[s, 0 * s, 0 * s])
    np.testing.assert_allclose(tree.end_pose[p], [6.0, 0.0, 0.0])


def test_left_curvature_turns_left():
    """Turn 0, then the largest left curvature twice: y > 0 and psi > 0, growing.

    κ = 1/3 m⁻¹ for 6 m: psi = 2 rad, end at (3 sin 2, 3 (1 - cos 2)) = (2.73, 4.25).
    """
    tree = load_tree("default")
    p = np.flatnonzero(
        (tree.turn_angle == 0) & np.all(np.isclose(tree.curvatures, 1 / 3), axis=1)
    ).item()
    xyp = tree.poses[driving_ids(tree, p)]
    assert (xyp[:, 1] > 0).all() and (xyp[:, 2] > 0).all()
    assert (np.diff(xyp[:, 2]) > 0).all()
    np.testing.assert_allclose(tree.end_pose[p], [3 * math.sin(2), 3 * (1 - math.cos(2)), 2])


def test_mirrored_path_is_the_mirror_image():
    """Negating the turn and all curvatures mirrors the path about the x axis."""
    tree = load_tree("vlt")
    key = {
        (round(t, 9), *np.round(k, 9)): p
        for p, (t, k) in enumerate(zip(tree.turn_angle, tree.curvatures, strict=True))
    }
    for p in (3, 400, 9000):
        q = key[(round(-tree.turn_angle[p], 9), *np.round(-tree.curvatures[p], 9))]
        a, b = tree.poses[driving_ids(tree, p)], tree.poses[driving_ids(tree, q)]
        np.testing.assert_allclose(b[:, :2], a[:, :2] * [1, -1], atol=1e-12)
        np.testing.assert_allclose(wrap_angle(b[:, 2] + a[:, 2]), 0, atol=1e-12)


def test_shared_prefixes_share_indices(tree):
    """Paths with the same turn and first arc share those indices, and differ after them."""
    n_last = tree.spec.layers[-1].n_curvatures
    p, q = 0, 1  # lexicographic: same prefix, last curvature index 0 vs 1
    if n_last == 1:
        pytest.skip("one curvature in the last layer")
    assert (tree.path_nodes[p, :-1] == tree.path_nodes[q, :-1]).all()
    k = tree.n_poses[p] - tree.node_pose_count[tree.path_nodes[p, -1]]
    np.testing.assert_array_equal(tree.path_pose_index[p, :k], tree.path_pose_index[q, :k])
    assert not set(tree.path_pose_index[p, k : tree.n_poses[p]]) & set(
        tree.path_pose_index[q, k : tree.n_poses[q]]
    )
    # Each first-layer node (turn, κ₁) is one set of pose ids for all of its paths.
    first = tree.path_nodes[:, 1]
    n_t = tree.n_turn_poses
    n1 = tree.node_pose_count[first]
    for node in (first[0], first[-1]):
        rows = np.flatnonzero(first == node)
        assert len(rows) == tree.n_paths // len(np.unique(first))
        cols = n_t[rows[0]] + np.arange(n1[rows[0]])
        block = tree.path_pose_index[np.ix_(rows, cols)]
        assert (block == block[0]).all()
        assert (tree.segment_of_pose[block[0]] == node).all()


def test_to_world_matches_per_pose_loop(tree):
    pose = Pose(12.5, -3.0, 2.9)
    fast = tree.to_world(pose)
    ids = np.linspace(0, tree.n_unique_poses - 1, 200).astype(int)
    for i in ids:
        x, y, psi = tree.poses[i]
        wx, wy = rotate(np.array([x, y]), pose.psi) + [pose.x, pose.y]
        np.testing.assert_allclose(fast[i, :2], [wx, wy], atol=1e-12)
        assert abs(wrap_angle(fast[i, 2] - (psi + pose.psi))) < 1e-12
    assert (fast[:, 2] >= -math.pi).all() and (fast[:, 2] < math.pi).all()


def test_to_world_facing_north():
    """Rover at (1, 2) facing +y (north): forward (+x rover) → +y world, left → -x world.

    y ↑   · (1, 8) end of the straight path, heading +y
      |   ·
      |   o (1, 2) rover, facing north
      +------→ x
    """
    tree = load_tree("default")
    end = tree.to_world(Pose(1.0, 2.0, math.pi / 2), tree.end_pose[[tree.straight_path]])
    np.testing.assert_allclose(end, [[1.0, 8.0, math.pi / 2]], atol=1e-12)


def test_prefix_ends_one_metre_along():
    tree = load_tree("default")
    p = np.flatnonzero(
        np.isclose(tree.turn_angle, 2 * math.pi / 14) & np.isclose(tree.curvatures[:, 0], 1 / 3)
    )[0]
    pre = tree.prefix(p, 1.0)
    # Start of driving + samples at 0.25, 0.5, 0.75 + the end at 1.0 m
    assert pre.shape == (5, 3)
    np.testing.assert_allclose(pre[0], [0, 0, 2 * math.pi / 14])
    exact = arc_poses(np.array([0, 0, 2 * math.pi / 14]), 1 / 3, 1.0)
    np.testing.assert_allclose(pre[-1], exact, atol=1e-12)
    stored = driving_ids(tree, p)[3]  # the 4th driving sample is at s = 1.0 m
    np.testing.assert_allclose(pre[-1], tree.poses[stored], atol=1e-12)
    # Arc length of a constant-curvature arc: chord lengths sum to just under 1 m.
    chord = np.linalg.norm(np.diff(pre[:, :2], axis=0), axis=1).sum()
    assert 0.999 < chord <= 1.0


def test_prefix_exact_end_between_samples_and_across_arcs():
    """VLT: the first arc is 1 m; a 1.6 m prefix crosses onto the 2 m arc, between samples."""
    tree = load_tree("vlt")
    p = 1234
    k1, k2 = tree.curvatures[p, :2]
    pre = tree.prefix(p, 1.6)
    # 0, 0.25, 0.5, 0.75, 1.0 (end of arc 1), 1.25, 1.5, then 1.6 exactly: 8 rows
    assert pre.shape == (8, 3)
    a1 = arc_poses(np.array([0.0, 0.0, tree.turn_angle[p]]), k1, 1.0)
    np.testing.assert_allclose(pre[4, :2], a1[:2], atol=1e-12)
    np.testing.assert_allclose(pre[-1, :2], arc_poses(a1, k2, 0.6)[:2], atol=1e-12)
    assert abs(wrap_angle(pre[-1, 2] - (tree.turn_angle[p] + k1 + 0.6 * k2))) < 1e-12
    # Beyond the path's end a prefix stops at the end pose.
    np.testing.assert_allclose(tree.prefix(p, 99.0)[-1], tree.end_pose[p], atol=1e-12)


def test_cut_at_ends_paths_at_their_first_pose_inside(tree):
    """A goal circle 2 m ahead: the straight path is cut at its first pose inside (1.0 m
    along), every cut path ends inside, keeps its poses before, and the others stay whole."""
    goal, radius = np.array([2.0, 0.0]), 1.0
    inside = np.hypot(*(tree.poses[:, :2] - goal).T) <= radius
    cut = tree.cut_at(inside)
    s = tree.straight_path
    assert cut.reached[s] and cut.length[s] == pytest.approx(1.0)
    np.testing.assert_allclose(cut.end_pose[s, :2], [1.0, 0.0], atol=1e-9)
    for p in np.flatnonzero(cut.reached)[::37]:
        ids = cut.path_pose_index[p, : cut.n_poses[p]]
        whole = tree.path_pose_index[p, : tree.n_poses[p]]
        np.testing.assert_array_equal(ids, whole[: len(ids)])  # a prefix, in driving order
        assert inside[ids[-1]] and not inside[ids[:-1]].any()
        assert (cut.path_pose_index[p, cut.n_poses[p] :] == -1).all()
        np.testing.assert_array_equal(cut.end_pose[p], tree.poses[ids[-1]])
        assert cut.length[p] == pytest.approx(tree.pose_distance[ids[-1]])
    whole = ~cut.reached
    assert whole.any()
    np.testing.assert_array_equal(cut.path_pose_index[whole], tree.path_pose_index[whole])
    np.testing.assert_array_equal(cut.length[whole], tree.length[whole])


def test_cut_at_ignores_turn_poses_and_checks_its_input():
    tree = load_tree("default")
    # A circle around the rover holds every turn pose: no path is cut by its turn.
    on_rover = np.hypot(tree.poses[:, 0], tree.poses[:, 1]) < 0.1
    cut = tree.cut_at(on_rover)
    assert not cut.reached.any() and cut.path_pose_index is tree.path_pose_index
    with pytest.raises(ValueError, match=r"\(U,\)"):
        tree.cut_at(np.zeros(3, bool))


def test_arrays_are_read_only():
    tree = load_tree("default")
    assert load_tree("default") is tree  # cached
    with pytest.raises(ValueError):
        tree.poses[0, 0] = 1.0


def test_every_tree_config_loads():
    assert set(tree_names()) >= {"default", "bt", "dt", "vlt"}
    for name in tree_names():
        assert load_tree(name).spec.name == name


def test_unknown_tree_name_lists_valid_names():
    with pytest.raises(TreeConfigError, match="valid names: .*default"):
        load_tree("nope")


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"pose_spacing": -0.25}, "tree.pose_spacing must be a positive"),
        ({"n_turns": 0}, "tree.n_turns must be a whole number"),
        ({"n_turns": 4, "max_turn_deg": 90}, r"tree.n_turns = 4 is even .* use an odd n_turns"),
        ({"max_turn_deg": 270}, r"tree.max_turn_deg must be in \(0, 180\]"),
        ({"turn_check_step_deg": 0}, "tree.turn_check_step_deg must be a positive"),
        ({"layers": []}, "tree.layers is empty"),
        ({"layers": [{"arc_length": -3.0, "n_curvatures": 11}]}, r"layers\[0\].arc_length"),
        ({"layers": [{"arc_length": 3.0, "n_curvatures": 0}]}, r"layers\[0\].n_curvatures must"),
        ({"layers": [{"arc_length": 3.0, "n_curvatures": 10}]}, r"even.*no straight arc; use 11"),
        ({"layers": [{"arc_length": 3.0}]}, r"layers\[0\] is missing key n_curvatures"),
        ({"layers": [{"arc_length": 3, "n_curvatures": 3, "radius": 1}]}, "unknown key"),
        ({"min_turn_radius": None}, "no min_turn_radius"),
        ({"n_turn": 14}, r"unknown key\(s\) tree.n_turn"),
    ],
)
def test_validation_names_the_key_and_the_fix(change, match):
    cfg = {**TINY, **change}
    with pytest.raises(TreeConfigError, match=match):
        TreeSpec.from_config(cfg)


def test_missing_key_is_named():
    cfg = {k: v for k, v in TINY.items() if k != "pose_spacing"}
    with pytest.raises(TreeConfigError, match="missing key tree.pose_spacing"):
        TreeSpec.from_config(cfg)
