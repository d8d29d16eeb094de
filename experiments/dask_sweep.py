"""The sweep's side on the Dask cluster: one task a run (``run_part``), the order in which
tasks are handed out (``Tasks``), and the progress shown while they run
(``experiments.reproduce`` plans the runs and owns the command line)."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import heapq
import importlib.util
import io
import itertools
import logging
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tqdm import tqdm

from experiments import arm_environment_change as arm
from experiments import legged_leg_failure as legged
from qdsega.adopt import kept_state
from qdsega.io import read_csv
from qdsega.rundir import CONFIG, METRICS, SUMMARY, in_use

if TYPE_CHECKING:
    from experiments.reproduce import SweepRun

HEARTBEAT_S = 60.0  # a progress line at least this often when stderr is not a terminal
LOCK_POLL_S = 5.0  # how often a task looks whether another process still holds its run


def _generations_done(path: Path) -> int:
    try:
        return len(read_csv(path / METRICS))
    except (OSError, ValueError):
        return 0


def _finished(path: Path, stop_after: int | None) -> bool:
    """Whether the task of ``path`` has nothing left to do: the run is finished, or (a
    first part) its state at the change is kept (written after its metrics row)."""
    return (path / SUMMARY).exists() or (
        stop_after is not None and (path / kept_state(stop_after)).exists()
        and _generations_done(path) >= stop_after)


def run_part(out: str, run: SweepRun, *, stop_after: int | None = None,
             start_from: SweepRun | None = None) -> dict[str, Any]:
    """One task, in a worker: ``run`` in ``OUT/run.path`` until ``stop_after`` generations
    (or the end), skipped when done, resumed when unfinished, else started (from the state
    of ``start_from`` before the change with ``--from``). Raises RuntimeError with the
    run's one-line error when it fails."""
    path = Path(out) / run.path
    if _finished(path, stop_after):
        return {"path": run.path, "ran": False}
    while in_use(path):  # e.g. a worker of a sweep killed a moment ago: wait until it ends
        time.sleep(LOCK_POLL_S)
    if _finished(path, stop_after):  # ... which may have finished it
        return {"path": run.path, "ran": False}
    argv = [*run.argv(), "--out", str(path), "--quiet"]
    if (path / CONFIG).exists():
        argv.append("--resume")
    elif start_from is not None:
        if path.exists():  # a copy killed before its config.json: nothing of it to keep
            shutil.rmtree(path)
        argv += ["--from", str(Path(out) / start_from.path)]
    module = arm if run.experiment == "arm" else legged
    errors = io.StringIO()
    start = time.perf_counter()
    try:
        with contextlib.redirect_stderr(errors):
            module.main(argv, stop_after=stop_after)
    except SystemExit as exit_:
        if exit_.code:
            message = errors.getvalue().strip().splitlines()
            raise RuntimeError(f"{run.path}: {message[-1] if message else exit_.code}") from None
    return {"path": run.path, "ran": True, "wall_s": round(time.perf_counter() - start, 1)}


def open_client(*, scheduler: str | None, workers: int):
    """A Dask client: of the cluster at ``scheduler``, or of a new ``LocalCluster`` of
    ``workers`` processes with one thread each (a run is single-threaded Python and numba;
    MuJoCo's batches release the GIL on their own threads)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="10s")
    cluster = LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True,
        # no memory limit: a run bounds its own memory, and a worker Dask kills at its
        # limit would lose the generation in progress
        memory_limit=0, silence_logs=logging.ERROR,
        dashboard_address=":0")  # a free port: no clash with another sweep
    return Client(cluster)


def dashboard(client) -> str:
    """The dashboard's address, or "" (its pages need bokeh)."""
    if importlib.util.find_spec("bokeh") is None:
        return ""
    try:
        return client.dashboard_link or ""
    except Exception:  # noqa: BLE001 - no dashboard is no error
        return ""


@dataclass
class Tasks:
    """A sweep's tasks on its cluster. A run is one task, but an arm goal run's generations
    before the change are a task of their own (its *first part*), and the runs that need
    them (the goal run's rest, the orbit run with ``--from``) become ready when it has
    ended (submitted with it as a dependency, Dask would place them on the worker that ran
    it). Tasks are handed to the cluster only as worker threads come free, highest priority
    first: submitted all at once, their keys sharing no task group, Dask gave every one of
    them to the same worker while the other sat idle."""

    client: Any
    out: Path
    runs: list[SweepRun]
    ends: dict[Any, SweepRun] = dataclasses.field(default_factory=dict)  # future -> run
    kept: list[SweepRun] = dataclasses.field(default_factory=list)  # finished before
    #: first part -> the runs waiting for it, with their --from source and priority
    waiting: dict[Any, list[tuple[SweepRun, SweepRun | None, int]]] = dataclasses.field(
        default_factory=dict)
    in_flight: set = dataclasses.field(default_factory=set)  # submitted, not yet ended
    #: a heap of (-priority, order, run, options, runs waiting for it or None)
    ready: list = dataclasses.field(default_factory=list)

    def __post_init__(self) -> None:
        self.tag = hashlib.sha256(str(self.out.resolve()).encode()).hexdigest()[:8]
        self._order = itertools.count()  # ties of priority: first made ready, first

    def _make_ready(self, run: SweepRun, priority: int, waiting: list | None = None,
                    **options: Any) -> None:
        heapq.heappush(self.ready, (-priority, next(self._order), run, options, waiting))

    def start(self) -> None:
        """Make every run that is not finished ready (``runs`` come longest first, and are
        prioritised so; a first part just above its own run). Finished runs go to ``kept``
        without a task (a task would wait behind the long ones for nothing)."""
        by_path = {r.path: r for r in self.runs}
        firsts: dict[str, list] = {}
        self.kept = [r for r in self.runs if _finished(self.out / r.path, None)]
        for rank, run in zip(range(len(self.runs), 0, -1), self.runs, strict=True):
            if run in self.kept:
                continue
            if run.experiment != "arm":
                self._make_ready(run, 2 * rank)
                continue
            goal = dataclasses.replace(run, case="goal")
            start_from = by_path.get(goal.path) if run.case == "orbit" else None
            b = goal.generations_before()
            if _finished(self.out / goal.path, b):  # its first part is done already
                self._make_ready(run, 2 * rank, start_from=start_from)
                continue
            if goal.path not in firsts:
                firsts[goal.path] = []
                self._make_ready(goal, 2 * rank + 1, waiting=firsts[goal.path], stop_after=b)
            firsts[goal.path].append((run, start_from, 2 * rank))

    def fill(self) -> None:
        """Submit ready tasks, highest priority first, while a worker thread is free."""
        try:
            slots = sum(w.get("nthreads", 1) for w in
                        self.client.scheduler_info()["workers"].values())
        except Exception:  # noqa: BLE001 - the scheduler's answer is only a hint
            slots = 1
        while self.ready and len(self.in_flight) < max(slots, 1):
            priority, _, run, options, waiting = heapq.heappop(self.ready)
            key = f"{run.path}@{options['stop_after']}" if "stop_after" in options else run.path
            future = self.client.submit(run_part, str(self.out), run, key=f"{key}@{self.tag}",
                                        pure=False, priority=-priority, **options)
            self.in_flight.add(future)
            if waiting is None:
                self.ends[future] = run
            else:
                self.waiting[future] = waiting

    def first_part_ended(self, future: Any) -> list[tuple[SweepRun, Any]]:
        """Make the runs waiting for this first part ready; if it failed, return them with
        it (they fail with it) instead."""
        waiting = self.waiting.pop(future)
        if future.status != "finished":
            return [(run, future) for run, _, _ in waiting]
        for run, start_from, priority in waiting:
            self._make_ready(run, priority, start_from=start_from)
        return []


def _running(out: Path, paths: set[str]) -> set[str]:
    """The runs a process is in now: each holds its directory's lock while it runs."""
    return {p for p in paths if in_use(out / p)}


def progress(tasks: Tasks) -> list[str]:
    """Wait for every task, showing runs done / running / left (a bar on a terminal, a line
    at each run's end and every ``HEARTBEAT_S`` in a log); returns the failed runs' errors,
    each printed as it happens."""
    from dask.distributed import wait

    out, total, failures = tasks.out, len(tasks.runs), []
    paths = {r.path: r for r in tasks.runs}
    link = dashboard(tasks.client)
    tty = sys.stderr.isatty()
    bar = tqdm(total=total, initial=len(tasks.kept), desc="runs", unit="run", disable=not tty,
               dynamic_ncols=True)
    done, last = len(tasks.kept), 0.0
    tasks.fill()
    while tasks.in_flight:
        try:
            finished, _ = wait(set(tasks.in_flight), timeout=1.0 if tty else HEARTBEAT_S,
                               return_when="FIRST_COMPLETED")
        except TimeoutError:
            finished = set()
        except Exception:  # noqa: BLE001 - e.g. cancelled tasks (the scheduler lost them)
            finished = {f for f in tasks.in_flight if f.done()}
            if not finished:
                raise
        tasks.in_flight -= finished
        ended = []
        for future in finished:
            if future in tasks.waiting:  # a first part: its runs go on, or fail with it
                ended += tasks.first_part_ended(future)
            else:
                ended.append((tasks.ends[future], future))
        tasks.fill()
        for run, future in ended:
            done += 1
            if future.status != "finished":
                failures.append(_failure(run, future))
                tqdm.write(f"failed: {failures[-1]}", file=sys.stderr)
        running = _running(out, set(paths)) - {r.path for f, r in tasks.ends.items() if f.done()}
        now = time.monotonic()
        if tty:
            bar.update(len(ended))
            bar.set_postfix_str(f"{len(running)} running" + (f", {link}" if link else ""))
        elif ended or now - last >= HEARTBEAT_S:
            last = now
            where = ", ".join(f"{p} {_generations_done(out / p)}/{paths[p].generations()}"
                              for p in sorted(running))
            print(f"{time.strftime('%H:%M:%S')} runs: {done}/{total} done, {len(running)} "
                  f"running, {total - done - len(running)} left"
                  + (f" ({where})" if where else "") + (f"; dashboard {link}" if link else ""),
                  file=sys.stderr, flush=True)
    bar.close()
    return failures


def _failure(run: SweepRun, future: Any) -> str:
    """One line: which run failed and why (a run whose goal run failed says so)."""
    if future.status == "cancelled":
        return f"{run.path}: cancelled (the cluster lost it); rerun the sweep to resume"
    err = future.exception()
    text = str(err) if isinstance(err, RuntimeError) else f"{type(err).__name__}: {err}"
    if text.startswith(f"{run.path}:"):
        return text
    return f"{run.path}: the run it starts from failed: {text}" if run.case == "orbit" \
        or isinstance(err, RuntimeError) else f"{run.path}: {text}"
