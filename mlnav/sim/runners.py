"""Where Monte Carlo trials execute (``conf/runner/``): a local process pool or a Ray cluster.

A runner's ``map(specs, cfg, make_worker)`` builds one worker per pool process or Ray actor
with ``make_worker(cfg)`` (the Monte Carlo passes :class:`mlnav.sim.montecarlo.TrialWorker`)
and calls its ``run(spec)`` for each spec. A trial's result depends only on its spec and the
config, so the backends give identical per-trial results (timings aside). A worker builds its
planner, and with it its ONNX Runtime session (threads from ``heuristic.threads``, 1 by
default), once, and keeps it for every trial it runs. Results stream back as trials finish,
so the caller can store each one at once (resume after a kill loses at most the trials in
flight).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, Protocol

from mlnav.config import as_dict
from mlnav.workers import init_worker, sigint_ignored


class Worker(Protocol):
    """What a runner drives: built once per process or actor, then run on spec after spec."""

    def run(self, spec: Any) -> dict[str, Any]: ...


# Builds a worker from the run's config; picklable (a module-level class or function), since
# pool processes and Ray actors build their own.
WorkerFactory = Callable[[dict[str, Any]], Worker]

_WORKER: Worker | None = None  # the pool process's worker


def _init_worker(cfg: dict[str, Any], threads: int, make_worker: WorkerFactory) -> None:
    global _WORKER
    init_worker()  # dies with the parent; Ctrl-C is the parent's to handle
    _limit_threads(threads)
    _WORKER = make_worker(cfg)


def _run_one(spec: Any) -> dict[str, Any]:
    assert _WORKER is not None
    return _WORKER.run(spec)


def _limit_threads(threads: int) -> None:
    """One worker per core: numpy/OpenCV/ORT threads inside a worker only oversubscribe."""
    os.environ["OMP_NUM_THREADS"] = str(threads)
    import cv2

    cv2.setNumThreads(threads)


class LocalRunner:
    """A process pool of ``workers`` processes (1 = in this process, no pool)."""

    def __init__(self, workers: int = 1, threads_per_worker: int = 1):
        if workers < 1:
            raise ValueError(f"runner.workers must be >= 1, got {workers}")
        self.workers = workers
        self.threads = threads_per_worker
        self.parallelism = 0  # trials the last map ran at once (0: none ran)

    def map(
        self, specs: Sequence[Any], cfg: Mapping[str, Any], make_worker: WorkerFactory
    ) -> Iterator[dict[str, Any]]:
        if not specs:
            return
        cfg = as_dict(cfg, "evaluate")
        if self.workers == 1 or len(specs) == 1:
            self.parallelism = 1
            worker = make_worker(cfg)
            for s in specs:
                yield worker.run(s)
            return
        import multiprocessing as mp

        # spawn: a fresh interpreter per worker (no forked ORT/OpenMP thread state)
        ctx = mp.get_context("spawn")
        n = self.parallelism = min(self.workers, len(specs))
        init = (cfg, self.threads, make_worker)
        with sigint_ignored():  # the workers start here (see mlnav.workers)
            pool = ctx.Pool(n, initializer=_init_worker, initargs=init)
        with pool:  # leaving it (done, error, interrupt) terminates the workers
            yield from pool.imap_unordered(_run_one, specs, chunksize=1)


class RayRunner:
    """Ray actors, one per CPU, each holding a planner and an ORT session; trials are sent in
    batches of ``batch_size`` (a task per batch), at most two batches queued per actor.

    ``address`` None starts a local Ray cluster of ``num_cpus`` (all cores when None) and
    shuts it down afterwards; ``"auto"`` or ``"ray://host:10001"`` joins a running cluster.
    """

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        num_actors: int | None = None,
        batch_size: int = 2,
        threads_per_worker: int = 1,
        object_store_memory_mb: int | None = 256,
    ):
        if batch_size < 1:
            raise ValueError(f"runner.batch_size must be >= 1, got {batch_size}")
        self.address = address
        self.num_cpus = num_cpus
        self.num_actors = num_actors
        self.batch_size = batch_size
        self.threads = threads_per_worker
        self.object_store_memory_mb = object_store_memory_mb
        self.parallelism = 0  # actors of the last map (0: none ran)

    def map(
        self, specs: Sequence[Any], cfg: Mapping[str, Any], make_worker: WorkerFactory
    ) -> Iterator[dict[str, Any]]:
        if not specs:
            return
        try:
            import ray
        except ImportError as e:  # pragma: no cover - ray is a dependency
            raise ValueError("runner=ray needs the ray package: pip install 'ray>=2.9'") from e
        cfg = as_dict(cfg, "evaluate")
        started = False
        if not ray.is_initialized():
            kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.address:
                kw["address"] = self.address
            else:
                kw["num_cpus"] = self.num_cpus or os.cpu_count()
                if self.object_store_memory_mb:
                    kw["object_store_memory"] = int(self.object_store_memory_mb) * 2**20
            ray.init(**kw)
            started = True
        try:
            yield from self._map(ray, list(specs), cfg, make_worker)
        finally:
            if started:
                ray.shutdown()

    def _map(
        self, ray: Any, specs: list[Any], cfg: dict[str, Any], make_worker: WorkerFactory
    ) -> Iterator[dict[str, Any]]:
        threads = self.threads

        @ray.remote(num_cpus=1)
        class TrialActor:
            def __init__(self, cfg: dict[str, Any]):
                _limit_threads(threads)
                self.worker = make_worker(cfg)

            def run_batch(self, batch: list[Any]) -> list[dict[str, Any]]:
                return [self.worker.run(s) for s in batch]

        n_cpus = int(ray.available_resources().get("CPU", 1))
        batches = [specs[i : i + self.batch_size] for i in range(0, len(specs), self.batch_size)]
        n = self.parallelism = max(1, min(self.num_actors or n_cpus, n_cpus, len(batches)))
        cfg_ref = ray.put(cfg)
        actors = [TrialActor.remote(cfg_ref) for _ in range(n)]
        pending: dict[Any, int] = {}
        queue = list(batches)
        for i, actor in enumerate(actors):
            for _ in range(2):
                if queue:
                    pending[actor.run_batch.remote(queue.pop(0))] = i
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            ref = ready[0]
            i = pending.pop(ref)
            if queue:
                pending[actors[i].run_batch.remote(queue.pop(0))] = i
            yield from ray.get(ref)
        for a in actors:
            ray.kill(a)


def make_runner(cfg: Mapping[str, Any]) -> LocalRunner | RayRunner:
    """The backend a ``runner`` config names (``kind: local | ray``)."""
    cfg = dict(as_dict(cfg, "runner"))
    kind = cfg.pop("kind", "local")
    cfg.pop("_target_", None)
    if kind == "local":
        valid = ("workers", "threads_per_worker")
        runner_cls: Any = LocalRunner
    elif kind == "ray":
        valid = (
            "address",
            "num_cpus",
            "num_actors",
            "batch_size",
            "threads_per_worker",
            "object_store_memory_mb",
        )
        runner_cls = RayRunner
    else:
        raise ValueError(f"runner.kind {kind!r} unknown; use runner=local or runner=ray")
    bad = sorted(set(cfg) - set(valid))
    if bad:
        raise ValueError(f"runner ({kind}): unknown key(s) {bad}; valid: {', '.join(valid)}")
    return runner_cls(**cfg)
