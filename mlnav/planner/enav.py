"""ENav's search (docs/concepts.md, The planner): greedy ACE over ranked paths, with a per-cycle
pose cache.

Paths are taken in rank order (C_goal for ENav, α·C_goal + β·C_proxy for MLNav). ACE checks a
path's poses in driving order and stops at its first failing pose, as ENav's ACE does; a pose
shared by several paths (the tree's shared prefixes) is checked once per cycle. The search
stops once a path has passed **and** ``min_ace_checks`` pose checks were made (0 for the †
variants: take the first passing path), counting pose by pose, so it may stop mid-path (that
path is left undecided and cannot be chosen): once a path passed, a cycle makes exactly
``min_ace_checks`` checks unless the paths run out first. It also stops when every path was
evaluated, or when the per-cycle budget is spent. Among the passing paths it picks the lowest
C_goal + ACE cost.

``pose_order="risk"`` (fail-first, an addition to the paper) also uses the heuristic inside a
path: its unchecked poses are checked in descending p·m, the predicted failure p of the pose
times the number m of tree paths through it — the expected number of paths one check rejects
(:func:`fail_first_key`; ties in driving order) — and a path with any known failing pose is
decided without a check. Ordering by p alone rejects a failing path in fewer checks but, in a
cycle where every path fails, checks leaves (m = 1) before the shared arcs whose failure
rejects whole subtrees; ``benchmarks/bench_pose_order.py`` replays drives and counts the
checks of each order. With ``min_ace_checks`` 0 the chosen path does not depend on the order
(a path passes iff all its poses pass), so a † drive is the same in either order and only its
checks differ.

A path that passed becomes the choice only if the planner's ``vet`` also passes it: the motion
the rover would execute of it, verified at the truth's spacing (``Planner``).

Safety does not depend on the ranking or the pose order: a path is chosen only if every one of
its poses passed ACE on the rover's map. A ranking or risk, however wrong, can only cost more
checks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

# check_fn(pose_ids (K,) int) -> (passed (K,) bool, cost (K,) float): ACE of unique tree poses.
CheckFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
# vet_fn(path) -> bool: whether a path whose poses all passed may be chosen (the planner's
# verification of the motion it would execute, at the truth's spacing).
VetFn = Callable[[int], bool]

POSE_ORDERS = ("driving", "risk")


@dataclass(frozen=True)
class SearchParams:
    """``min_ace_checks``: keep evaluating until this many pose checks even after a pass (ENav:
    275; † variants: 0). ``budget_checks``: stop after this many checks in a cycle (None: no
    limit) — the rover then has no path this cycle unless one passed. ``pose_order``: the
    order of the checks inside a path, ``driving`` (ENav's, the paper's) or ``risk``
    (fail-first by the heuristic's scores; driving order when a cycle has no usable scores)."""

    min_ace_checks: int = 275
    budget_checks: int | None = None
    pose_order: str = "driving"

    def __post_init__(self) -> None:
        if self.pose_order not in POSE_ORDERS:
            raise ValueError(
                f"search.pose_order must be one of {', '.join(POSE_ORDERS)}, "
                f"got {self.pose_order!r}"
            )


@dataclass
class PathOutcome:
    path: int  # index into the tree
    rank: int  # position in the evaluation order (0 = first evaluated)
    passed: bool
    ace_cost: float  # sum of pose costs; inf if it failed
    checks: int  # new pose checks this path needed (cache hits are free)


@dataclass
class PlanResult:
    """One cycle's search: the chosen path (None if none passed) and what it took.

    The evaluated paths are kept as arrays in evaluation order (``evaluated`` gives them as
    :class:`PathOutcome` objects): a cycle on rough ground can evaluate thousands of paths
    that a cached failure decides without a check.
    """

    chosen: int | None
    ace_checks: int
    eval_path: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    eval_passed: np.ndarray = field(default_factory=lambda: np.empty(0, bool))
    eval_cost: np.ndarray = field(default_factory=lambda: np.empty(0))
    eval_checks: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))

    @property
    def paths_evaluated(self) -> int:
        return len(self.eval_path)

    @property
    def evaluated(self) -> list[PathOutcome]:
        return [
            PathOutcome(int(p), r, bool(ok), float(c), int(n))
            for r, (p, ok, c, n) in enumerate(
                zip(self.eval_path, self.eval_passed, self.eval_cost, self.eval_checks, strict=True)
            )
        ]

    @property
    def first_pass_rank(self) -> int | None:
        """Rank (0-based) of the first evaluated path that passed."""
        hits = np.flatnonzero(self.eval_passed)
        return int(hits[0]) if hits.size else None


def _decided_by_cache(state: np.ndarray, path_pose_index: np.ndarray) -> np.ndarray:
    """(P,) True where a path's fate needs no new check because, in driving order, a pose
    known to fail comes before any unchecked pose (padding counts as passed)."""
    s = np.where(path_pose_index >= 0, state[np.maximum(path_pose_index, 0)], 1)
    length = s.shape[1]
    first_unknown = np.where((s == 0).any(axis=1), np.argmax(s == 0, axis=1), length)
    first_fail = np.where((s == 2).any(axis=1), np.argmax(s == 2, axis=1), length)
    return first_fail < first_unknown


def _decided_by_any_failure(state: np.ndarray, path_pose_index: np.ndarray) -> np.ndarray:
    """(P,) True where a path has a pose known to fail (fail-first: the path is decided)."""
    s = np.where(path_pose_index >= 0, state[np.maximum(path_pose_index, 0)], 1)
    return (s == 2).any(axis=1)


def fail_first_key(
    pose_risk: np.ndarray, path_pose_index: np.ndarray, n_unique_poses: int
) -> np.ndarray:
    """(U,) p·m: each unique pose's predicted failure times the number of paths through it.

    Raises ValueError unless ``pose_risk`` holds one finite number per unique pose.
    """
    risk = np.asarray(pose_risk, dtype=np.float64)
    if risk.shape != (n_unique_poses,) or not np.isfinite(risk).all():
        raise ValueError(
            f"pose_risk must be {n_unique_poses} finite numbers, one per unique pose, got "
            f"shape {risk.shape}; pass None to check in driving order"
        )
    ids = path_pose_index[path_pose_index >= 0]
    return risk * np.bincount(ids, minlength=n_unique_poses)


class _Evaluations:
    """The evaluated paths of one cycle, in evaluation order, collected as array chunks."""

    def __init__(self) -> None:
        self.path: list[np.ndarray] = []
        self.passed: list[np.ndarray] = []
        self.cost: list[np.ndarray] = []
        self.checks: list[np.ndarray] = []

    def add_failed(self, paths: np.ndarray) -> None:
        """Paths a cached failure decided: failed, at no check."""
        n = len(paths)
        self.path.append(paths)
        self.passed.append(np.zeros(n, bool))
        self.cost.append(np.full(n, np.inf))
        self.checks.append(np.zeros(n, np.int64))

    def add(self, path: int, passed: bool, ace_cost: float, checks: int) -> None:
        self.path.append(np.array([path]))
        self.passed.append(np.array([passed]))
        self.cost.append(np.array([ace_cost]))
        self.checks.append(np.array([checks]))

    def result(self, chosen: int | None, ace_checks: int) -> PlanResult:
        cat = np.concatenate
        return PlanResult(
            chosen=chosen,
            ace_checks=ace_checks,
            eval_path=cat(self.path) if self.path else np.empty(0, np.int64),
            eval_passed=cat(self.passed) if self.passed else np.empty(0, bool),
            eval_cost=cat(self.cost) if self.cost else np.empty(0),
            eval_checks=cat(self.checks) if self.checks else np.empty(0, np.int64),
        )


def _poses_to_check(ids: np.ndarray, state: np.ndarray, risk: np.ndarray | None) -> np.ndarray:
    """Positions in path ``ids`` of the poses to check, in checking order."""
    known = state[ids]
    if risk is None:
        # Only poses before the first cached failure could be checked (sequential ACE stops
        # there). In a tree the poses before a shared failing pose are shared too, but the
        # search does not rely on it.
        first_fail = int(np.argmax(known == 2)) if (known == 2).any() else len(ids)
        return np.flatnonzero(known[:first_fail] == 0)
    # Fail-first: highest p·m first (a known failure decided the path in bulk, so none is
    # cached here).
    todo_pos = np.flatnonzero(known == 0)
    return todo_pos[np.argsort(-risk[ids[todo_pos]], kind="stable")]


def _check_in_order(
    check: CheckFn, poses: np.ndarray, state: np.ndarray, cost: np.ndarray
) -> tuple[int, bool]:
    """ACE of ``poses`` (unique pose ids, in checking order) into the cycle's cache ``state``
    / ``cost``, stopping at the first failure as sequential ACE does. Returns (checks made,
    whether one failed)."""
    passed, pose_cost = check(poses)
    passed = np.asarray(passed, bool)
    # Later poses than the first failing one are not checked (computed in one batch here,
    # but neither counted nor cached).
    fail_at = int(np.argmax(~passed)) if (~passed).any() else len(passed)
    n_used = min(fail_at + 1, len(passed))
    used = poses[:n_used]
    state[used] = np.where(passed[:n_used], 1, 2)
    cost[used] = np.where(passed[:n_used], pose_cost[:n_used], np.inf)
    return n_used, fail_at < len(passed)


def enav_search(
    order: np.ndarray,
    path_pose_index: np.ndarray,
    n_poses: np.ndarray,
    c_goal: np.ndarray,
    check: CheckFn,
    n_unique_poses: int,
    params: SearchParams = SearchParams(),
    pose_risk: np.ndarray | None = None,
    vet: VetFn | None = None,
) -> PlanResult:
    """Greedy ACE search over ``order`` (path indices, best first); see the module docstring.

    Args:
        order: (P,) evaluation order.
        path_pose_index: (P, L) unique-pose indices of each path in driving order (-1 pad).
        n_poses: (P,) valid poses per path.
        c_goal: (P,) goal cost; the choice among passing paths is by C_goal + ACE cost.
        check: ACE of a batch of unique poses (the caller binds the map and the rover pose).
        n_unique_poses: size of the per-cycle cache (the tree's number of unique poses).
        pose_risk: (U,) predicted failure of each unique pose, used when
            ``params.pose_order == "risk"`` (None: driving order).
        vet: asked of a passing path before it becomes the best so far; a path it refuses
            counts as failed (None: every passing path may be chosen).
    """
    order = np.asarray(order, dtype=np.int64)
    risk = None
    if params.pose_order == "risk" and pose_risk is not None:
        risk = fail_first_key(pose_risk, path_pose_index, n_unique_poses)
    decide = _decided_by_cache if risk is None else _decided_by_any_failure
    # Per-cycle cache: 0 unknown, 1 passed, 2 failed; cost of passed poses.
    state = np.zeros(n_unique_poses, np.int8)
    cost = np.zeros(n_unique_poses, np.float64)
    checks = 0
    log = _Evaluations()
    best, best_value = None, np.inf
    decided = np.zeros(len(path_pose_index), bool)  # nothing is cached yet
    rank = 0
    while rank < len(order):
        if params.budget_checks is not None and checks >= params.budget_checks:
            break
        # Paths a cached failure decides are evaluated in bulk: failed, at no check.
        run = decided[order[rank:]]
        n_dead = int(np.argmin(run)) if not run.all() else len(run)
        if n_dead:
            log.add_failed(order[rank : rank + n_dead])
            rank += n_dead
            continue
        p = int(order[rank])
        ids = path_pose_index[p, : n_poses[p]]
        todo_pos = _poses_to_check(ids, state, risk)
        if best is not None:
            # A path already passed: checking stops the moment the count reaches the minimum,
            # mid-path if need be (that path stays undecided, so it cannot be chosen).
            todo_pos = todo_pos[: max(params.min_ace_checks - checks, 0)]
        new = 0
        if todo_pos.size:
            new, failed = _check_in_order(check, ids[todo_pos], state, cost)
            if failed:  # a new failure: it may decide other paths
                decided = decide(state, path_pose_index)
        checks += new
        path_passed = bool((state[ids] == 1).all())
        ace_cost = float(cost[ids].sum()) if path_passed else np.inf
        if path_passed and c_goal[p] + ace_cost < best_value and vet is not None:
            path_passed = vet(p)
            ace_cost = ace_cost if path_passed else np.inf
        log.add(p, path_passed, ace_cost, new)
        rank += 1
        if path_passed and c_goal[p] + ace_cost < best_value:
            best, best_value = p, float(c_goal[p] + ace_cost)
        if best is not None and checks >= params.min_ace_checks:
            break
    return log.result(best, checks)


def enav_search_reference(
    order: np.ndarray,
    path_pose_index: np.ndarray,
    n_poses: np.ndarray,
    c_goal: np.ndarray,
    check_one: Callable[[int], tuple[bool, float]],
    params: SearchParams = SearchParams(),
    pose_risk: np.ndarray | None = None,
    vet: VetFn | None = None,
) -> PlanResult:
    """The same search written plainly: one pose at a time, a dict as the cache (tests only)."""
    fail_first = params.pose_order == "risk" and pose_risk is not None
    n_unique = int(path_pose_index.max()) + 1 if path_pose_index.size else 0
    key = fail_first_key(pose_risk, path_pose_index, n_unique) if fail_first else None
    seen: dict[int, tuple[bool, float]] = {}
    checks = 0
    evaluated: list[PathOutcome] = []
    best, best_value = None, float("inf")
    for rank, p in enumerate(order):
        p = int(p)
        if params.budget_checks is not None and checks >= params.budget_checks:
            break
        new, ok, total = 0, True, 0.0
        ids = [int(u) for u in path_pose_index[p, : int(n_poses[p])]]
        if fail_first:
            if any(u in seen and not seen[u][0] for u in ids):
                ids = []  # a known failing pose decides the path: no check
                ok = False
            else:  # highest p·m first; sorted() is stable, so ties keep driving order
                ids = sorted(ids, key=lambda u: -float(key[u]))
        for u in ids:
            if u not in seen:
                if best is not None and checks + new >= params.min_ace_checks:
                    ok = False  # the minimum is reached mid-path: this path stays undecided
                    break
                seen[u] = check_one(u)
                new += 1
            passed, c = seen[u]
            if not passed:
                ok = False
                break
            total += c
        checks += new
        ace_cost = total if ok else float("inf")
        if ok and vet is not None and c_goal[p] + ace_cost < best_value and not vet(p):
            ok, ace_cost = False, float("inf")
        evaluated.append(PathOutcome(p, rank, ok, ace_cost, new))
        if ok and c_goal[p] + ace_cost < best_value:
            best, best_value = p, float(c_goal[p] + ace_cost)
        if best is not None and checks >= params.min_ace_checks:
            break
    return PlanResult(
        chosen=best,
        ace_checks=checks,
        eval_path=np.array([o.path for o in evaluated], np.int64),
        eval_passed=np.array([o.passed for o in evaluated], bool),
        eval_cost=np.array([o.ace_cost for o in evaluated], float),
        eval_checks=np.array([o.checks for o in evaluated], np.int64),
    )
