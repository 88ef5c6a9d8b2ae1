"""Interrupted stages: pool workers die with their parent, one line says how to resume, and
the same command resumes."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from mlnav.sim.montecarlo import read_trials_csv

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0"}
pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a live process, None once it is gone (a zombie is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] in "ZX" else (fields[0], int(fields[1]))


def descendants(pid: int) -> set[int]:
    parents = {int(p.name): s[1] for p in Path("/proc").iterdir() if p.name.isdigit()
               if (s := _stat(int(p.name)))}  # fmt: skip
    found, todo = set(), [pid]
    while todo:
        parent = todo.pop()
        kids = {c for c, p in parents.items() if p == parent}
        todo += kids - found
        found |= kids
    return found


def wait_gone(pids: set[int], seconds: float = 5.0) -> set[int]:
    """The processes of ``pids`` still alive after ``seconds``."""
    deadline = time.monotonic() + seconds
    while (alive := {p for p in pids if _stat(p)}) and time.monotonic() < deadline:
        time.sleep(0.05)
    return alive


def interrupt(cmd: list[str], ready: Callable[[], bool], sig: int, group: bool) -> str:
    """Start ``cmd``, send ``sig`` once ``ready()`` (to its process group, as a terminal's
    Ctrl-C does, or to the process alone, as ``kill`` does); checks that it and every process
    it started are gone within seconds and that it reports the interrupt in one line and
    nothing else; returns its stderr."""
    p = subprocess.Popen(cmd, cwd=ROOT, env=ENV, text=True, start_new_session=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    try:
        deadline = time.monotonic() + 180
        while not (ready() and len(descendants(p.pid)) >= 2) and p.poll() is None:
            assert time.monotonic() < deadline, "the run never got going"
            time.sleep(0.05)
        assert p.poll() is None, p.communicate()[1][-2000:]
        children = descendants(p.pid)
        (os.killpg if group else os.kill)(p.pid, sig)
        _, err = p.communicate(timeout=30)  # returns once no process holds its pipes
    finally:  # whatever failed, leave no process of the run behind
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
    assert not wait_gone(children), "workers outlived their parent"
    assert p.returncode == 128 + sig, err[-2000:]
    lines = [ln for ln in re.split(r"[\r\n]", err) if ln.strip()]
    name = signal.Signals(sig).name
    assert lines[-1].startswith(f"interrupted ({name}): finished work is kept; run the same "
                                f"command again to resume: python -m {cmd[2]} "), err  # fmt: skip
    assert not [ln for ln in lines[:-1] if not ln.startswith("dataset ")], err  # progress bar
    return err


def test_an_interrupted_dataset_stage_stops_its_workers_and_resumes(tmp_path):
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "pipelines.make_dataset", "scale=test", "dataset.workers=2",
           f"dataset.out_dir={out}", f"hydra.run.dir={tmp_path / 'hydra'}"]  # fmt: skip
    interrupt(cmd, lambda: bool(list(out.glob("*/shard-*.h5"))), signal.SIGTERM, group=False)
    kept = {p: p.stat().st_mtime_ns for p in out.glob("*/shard-*.h5")}
    assert kept and not (out / "index.json").exists()
    rerun = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    generated = int(re.search(r"\((\d+) generated", rerun.stdout).group(1))
    assert generated < 8 and (out / "index.json").is_file()  # 8 pairs at scale=test
    assert all(p.stat().st_mtime_ns == t for p, t in kept.items())  # finished shards kept


def test_an_interrupted_evaluation_stops_its_workers_and_resumes(tmp_path):
    out = tmp_path / "eval"
    cmd = [sys.executable, "-m", "pipelines.evaluate", "scale=test", "experiment=baseline",
           "runner.workers=2", "eval.progress=false", f"eval.out_dir={out}",
           f"eval.dataset_dir={tmp_path / 'no_dataset'}", "terrain.presets=[benign]",
           "eval.pairs_per_terrain=3", "eval.min_distance_m=3", "eval.max_distance_m=4",
           f"hydra.run.dir={tmp_path / 'hydra'}"]  # fmt: skip
    interrupt(cmd, lambda: bool(list(out.glob("trials/*.json"))), signal.SIGINT, group=True)
    done = len(list(out.glob("trials/*.json")))
    assert 1 <= done and not (out / "trials.csv").exists()
    rerun = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert f"3 trials ({3 - done} run now" in rerun.stdout
    assert len(read_trials_csv(out / "trials.csv")) == 3


PARENT = """
import multiprocessing as mp, os, signal, sys, time
sys.path.insert(0, {root!r})
from mlnav import workers

def child(how, ready):
    getattr(workers, how)()
    ready.set()
    time.sleep(30)

if __name__ == "__main__":
    ctx = mp.get_context("spawn")
    ready = ctx.Event()
    p = ctx.Process(target=child, args=(sys.argv[1], ready))
    p.start()
    ready.wait(60)
    print(p.pid, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)  # no cleanup in the parent at all
"""


@pytest.mark.parametrize("how", ["_kill_me_with_parent", "_exit_with_parent"])
def test_a_pool_worker_dies_with_its_killed_parent(tmp_path, how):
    """Each of the two ways init_worker uses on its own: the kernel's parent-death signal
    (Linux), and the watch on the pipe to the parent (anywhere)."""
    if how == "_kill_me_with_parent" and not sys.platform.startswith("linux"):
        pytest.skip("prctl is Linux only")
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent(PARENT.format(root=str(ROOT))))
    p = subprocess.Popen([sys.executable, str(script), how], stdout=subprocess.PIPE, text=True)
    child = int(p.stdout.readline())
    p.wait(timeout=30)
    assert not wait_gone({child}), f"{how}: the worker outlived its parent"
    p.stdout.close()
