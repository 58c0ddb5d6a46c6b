"""Where the runs execute: in this process, on the local cores, or on a Dask cluster.

Every engine calls the same :func:`.worker.run_task` (for runs in lanes :func:`.worker.run_batch`,
up to 8 runs per unit) on the same tasks, so the rows are the same wherever they ran; only
the order in which they finish differs (the table is written in sweep order).  The units
are handed out a few at a time (twice the number of workers in flight), so that a stop
request is honoured within about one unit: no new run
is started, and the runs already executing are finished and recorded.

- ``serial``: one run after another in this process (debugging, tests);
- ``process``: a :class:`concurrent.futures.ProcessPoolExecutor` with ``jobs`` workers
  (default: the cores this process may use); each worker loads the library once and exits
  when this process dies, even by ``kill -9`` (:func:`.worker.die_with_parent`);
- ``dask``: a Dask ``distributed`` cluster, given by its scheduler address (workers
  started with ``dask worker ADDRESS`` on machines where birthsim is installed and
  built the same way: each row records the library hash it ran with), or a
  ``LocalCluster`` of ``jobs`` single-threaded worker processes when no address is given.
  The LocalCluster's workers die with this process too, even by ``kill -9``: distributed
  ends a worker whose parent's pipe closes, and each worker also runs the sweep workers'
  watchdog (:class:`.dask_plugin.DieWithClient`: :func:`.worker.die_with_parent` without
  the death signal, whose firing depends on the thread that spawned the worker).  The workers of
  a cluster given by its address are that cluster's, not this process's: they stay.
"""
from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Callable, Iterable

from . import lanes as lanes_mod, worker

ENGINES = ("serial", "process", "dask")
log = logging.getLogger(__name__)


def default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:                     # not Linux
        return os.cpu_count() or 1


def execute(tasks: Iterable[dict], on_row: Callable[[dict], None], engine: str = "process", *,
            jobs: int | None = None, scheduler=None, generated: bool = True,
            stop: Callable[[], bool] = lambda: False, lanes: tuple | None = None) -> None:
    """Run ``tasks``; call ``on_row(row)`` in this process as each finishes.

    ``stop()`` is polled after each finished run: once true, no new run starts and the
    runs in flight are finished and passed to ``on_row``.  ``scheduler`` (dask): an
    address, a ``distributed.Client``, or None for a LocalCluster.  ``lanes``: ``(mode,
    n)`` to run tasks that share a scenario variant and controller ``n`` at a time through
    the lane driver (:func:`.worker.run_batch`; the others one by one); None: one by one.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r}; expected one of {', '.join(ENGINES)}")
    jobs = jobs or default_jobs()
    units = iter(tasks) if lanes is None else iter(lanes_mod.plan(list(tasks), lanes[1]))
    mode = None if lanes is None else lanes[0]
    if engine == "serial":
        for u in units:
            for row in _call(u, generated, mode):
                on_row(row)
            if stop():
                return
    elif engine == "process":
        _process(units, on_row, jobs, generated, stop, mode)
    else:
        _dask(units, on_row, jobs, scheduler, generated, stop, mode)


def _call(unit, generated: bool, mode) -> list[dict]:
    """The rows of one unit of work: a task (one run) or a list of tasks (one lane batch)."""
    if isinstance(unit, list):
        return worker.run_batch(unit, generated, mode)
    return [worker.run_task(unit, generated)]


def _unit_id(unit) -> str:
    return unit[0]["id"] + f"-x{len(unit)}" if isinstance(unit, list) else unit["id"]


class WorkerDied(RuntimeError):
    """A worker process of the pool ended abnormally (killed, out of memory)."""


def _process(it, on_row, jobs, generated, stop, mode=None):
    ctx = multiprocessing.get_context("spawn")      # no fork of a process that may hold threads
    running = set()
    stopping = False
    # The workers are spawned at the first submit, all at once (spawn context).  They are
    # started with SIGINT ignored -- an ignored signal stays ignored across exec, and
    # Python keeps it so -- so a Ctrl-C sent to the whole process group during their
    # start-up cannot interrupt them before worker.init runs: only this process handles it.
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        # the workers die with this process, even by kill -9 (worker.die_with_parent)
        ex = ProcessPoolExecutor(jobs, mp_context=ctx, initializer=worker.init,
                                 initargs=(generated, os.getpid(), main))

        def fill():
            while not stopping and len(running) < 2 * jobs:
                t = next(it, None)
                if t is None:
                    return
                running.add(ex.submit(_call, t, generated, mode))

        fill()
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)
    with ex:
        while running:
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for f in done:
                running.discard(f)
                if not f.cancelled():
                    try:
                        rows = f.result()
                    except BrokenProcessPool as exc:
                        raise WorkerDied(f"a sweep worker process died ({exc}); finished runs are recorded, "
                                         f"run the sweep again to resume") from None
                    for row in rows:
                        on_row(row)
            if not stopping and stop():
                stopping = True
                for f in list(running):
                    if f.cancel():
                        running.discard(f)
            fill()


def _dask(it, on_row, jobs, scheduler, generated, stop, mode=None):
    from distributed import Client, LocalCluster, as_completed

    logging.getLogger("distributed").setLevel(logging.WARNING)
    cluster = None
    own_client = not isinstance(scheduler, Client)
    if scheduler is None:
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.WARNING)
        client = Client(cluster)
        from .dask_plugin import DieWithClient
        client.register_plugin(DieWithClient(os.getpid()))     # the workers die with this process, even by kill -9
    elif isinstance(scheduler, str):
        client = Client(scheduler)
    else:
        client = scheduler
    try:
        client.wait_for_workers(1, timeout=120)
        nthreads = max(1, sum(client.nthreads().values()))
        tag = "c" if generated else "s"
        ac = as_completed()
        stopping = False

        def fill(n):
            for _ in range(n):
                t = next(it, None)
                if t is None:
                    return
                ac.add(client.submit(_call, t, generated, mode, key=f"birthsim-run-{_unit_id(t)}-{tag}"))

        fill(2 * nthreads)
        for f in ac:
            rows = f.result()
            f.release()
            for row in rows:
                on_row(row)
            if not stopping and stop():
                stopping = True
            if not stopping:
                fill(1)
    finally:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
