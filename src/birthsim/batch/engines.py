"""Where the runs execute: in this process, on the local cores, or on a Dask cluster.

Every engine calls the same :func:`.worker.run_task` on the same tasks, so the rows are
the same wherever they ran; only the order in which they finish differs (the table is
written in sweep order).  The runs are handed out a few at a time (twice the number of
workers in flight), so that a stop request is honoured within about one run: no new run
is started, and the runs already executing are finished and recorded.

- ``serial``: one run after another in this process (debugging, tests);
- ``process``: a :class:`concurrent.futures.ProcessPoolExecutor` with ``jobs`` workers
  (default: the cores this process may use); each worker loads the library once and exits
  when this process dies, even by ``kill -9`` (:func:`.worker.die_with_parent`);
- ``dask``: a Dask ``distributed`` cluster, given by its scheduler address (workers
  started with ``dask worker ADDRESS`` on machines where birthsim is installed and
  built the same way: each row records the library hash it ran with), or a
  ``LocalCluster`` of ``jobs`` single-threaded worker processes when no address is given.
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

from . import worker

ENGINES = ("serial", "process", "dask")
log = logging.getLogger(__name__)


def default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:                     # not Linux
        return os.cpu_count() or 1


def execute(tasks: Iterable[dict], on_row: Callable[[dict], None], engine: str = "process", *,
            jobs: int | None = None, scheduler=None, generated: bool = True,
            stop: Callable[[], bool] = lambda: False) -> None:
    """Run ``tasks``; call ``on_row(row)`` in this process as each finishes.

    ``stop()`` is polled after each finished run: once true, no new run starts and the
    runs in flight are finished and passed to ``on_row``.  ``scheduler`` (dask): an
    address, a ``distributed.Client``, or None for a LocalCluster.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r}; expected one of {', '.join(ENGINES)}")
    jobs = jobs or default_jobs()
    if engine == "serial":
        for t in tasks:
            on_row(worker.run_task(t, generated))
            if stop():
                return
    elif engine == "process":
        _process(iter(tasks), on_row, jobs, generated, stop)
    else:
        _dask(iter(tasks), on_row, jobs, scheduler, generated, stop)


class WorkerDied(RuntimeError):
    """A worker process of the pool ended abnormally (killed, out of memory)."""


def _process(it, on_row, jobs, generated, stop):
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
                running.add(ex.submit(worker.run_task, t, generated))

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
                        row = f.result()
                    except BrokenProcessPool as exc:
                        raise WorkerDied(f"a sweep worker process died ({exc}); finished runs are recorded, "
                                         f"run the sweep again to resume") from None
                    on_row(row)
            if not stopping and stop():
                stopping = True
                for f in list(running):
                    if f.cancel():
                        running.discard(f)
            fill()


def _dask(it, on_row, jobs, scheduler, generated, stop):
    from distributed import Client, LocalCluster, as_completed

    logging.getLogger("distributed").setLevel(logging.WARNING)
    cluster = None
    own_client = not isinstance(scheduler, Client)
    if scheduler is None:
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.WARNING)
        client = Client(cluster)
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
                ac.add(client.submit(worker.run_task, t, generated, key=f"birthsim-run-{t['id']}-{tag}"))

        fill(2 * nthreads)
        for f in ac:
            row = f.result()
            f.release()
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
