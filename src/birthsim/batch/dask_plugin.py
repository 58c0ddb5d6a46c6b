"""The Dask worker plugin of a sweep's LocalCluster: its workers die with the sweep (imported only with Dask).

A LocalCluster's nannies run in the client's process, so each worker process is a child of
the sweep.  :class:`DieWithClient` runs the watchdog of the process engine's workers in each
of them (:func:`birthsim.batch.worker.die_with_parent`: the worker exits within
``PARENT_POLL`` once its parent is gone, however it ended), without the death signal (the
kernel fires it when the *thread* that spawned the worker ends, and distributed spawns its
workers from threads of its own).  distributed has a guard of its own (a worker exits when its
parent's end of a pipe closes); this one does not depend on it.
"""
from __future__ import annotations

import os

from distributed.diagnostics.plugin import WorkerPlugin


class DieWithClient(WorkerPlugin):
    """Exit the worker process when process ``parent`` (the sweep, the LocalCluster's client) ends.

    Installed only where the worker's parent is that process: a worker with another parent (a
    nanny process of its own, another machine) belongs to its cluster and is left alone.
    """

    name = "birthsim-die-with-client"
    idempotent = True

    def __init__(self, parent: int):
        self.parent = int(parent)

    def setup(self, worker):
        if os.getppid() == self.parent:
            from .worker import die_with_parent
            die_with_parent(self.parent, deathsig=False)
