"""A sweep's results on disk: one JSON line per finished run, appended durably; the CSV rebuilt from it.

``results.jsonl`` is the record: each finished run is one line (``json.dumps`` of its
row, task included), written and flushed to the operating system as it arrives, so an
interruption of the sweep at any moment (Ctrl-C, ``kill -9``, a crash of Python) loses at
most the runs that were executing.  The file is fsynced every :data:`SYNC_ROWS` rows or
:data:`SYNC_S` seconds, whichever comes first, and when the store is closed (the end of the
sweep, or its stop on an interrupt or an error): a crash of the *machine* (power, kernel)
loses at most the rows of the last :data:`SYNC_S` seconds, which the next sweep runs
again.  (Fsyncing every row cost a disk flush per run, more than a run's metrics.)  A line
cut short by a crash is dropped when the file is next opened; the run is then simply run
again.  Only one process writes a folder at a time (an advisory lock on ``.lock``).

``results.csv`` is derived: rebuilt from the record after every sweep, one row per run of
the current sweep file, in the sweep's order (so it does not depend on which worker
finished first).
"""
from __future__ import annotations

import csv
import fcntl
import json
import logging
import os
import time
from pathlib import Path

from .. import inputs
from .spec import SweepError

log = logging.getLogger(__name__)

SYNC_ROWS = 64     # rows between two fsyncs of the record at most (a 300-run sweep: 5 fsyncs, not 300)  [own]
SYNC_S = 1.0       # s between two fsyncs of the record at most: what a machine crash may lose  [own]

RESULTS = "results.jsonl"
TABLE = "results.csv"
LOCK = ".lock"


class StoreBusyError(RuntimeError):
    """Another sweep is writing the same folder."""


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def repair(path: Path) -> int:
    """Drop a last line cut short by a crash; return the number of bytes dropped."""
    if not path.exists():
        return 0
    inputs.open_checked(path, inputs.RESULTS_MAX, SweepError).close()      # a regular file, capped
    with open(path, "rb+") as f:
        data = f.read()
        if not data or data.endswith(b"\n"):
            return 0
        keep = data.rfind(b"\n") + 1
        f.truncate(keep)
        f.flush()
        os.fsync(f.fileno())
    log.warning("%s: dropped an unfinished last line (%d bytes); that run will run again", path, len(data) - keep)
    return len(data) - keep


def read(path: Path) -> dict:
    """The finished runs of a results file, by id (the first row of an id wins)."""
    rows = {}
    path = Path(path)
    if not path.exists():
        return rows
    lines = inputs.read_text(path, inputs.RESULTS_MAX, SweepError).split("\n")   # a regular file, capped
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines) - 1:          # an unfinished last line: ignored
                continue
            raise SweepError(f"{path}:{i + 1}: not a JSON line; the file is damaged") from None
        rows.setdefault(row["id"], row)
    return rows


class Store:
    """The results folder of one sweep, opened for appending (a context manager)."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.path = self.folder / RESULTS
        self._f = None
        self._lock = None
        self._unsynced = 0
        self._synced_at = 0.0

    def __enter__(self):
        self.folder.mkdir(parents=True, exist_ok=True)
        self._lock = open(self.folder / LOCK, "w")
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            raise StoreBusyError(f"{self.folder}: another sweep is writing this folder") from None
        new = not self.path.exists()
        repair(self.path)
        self._f = open(self.path, "a", encoding="utf-8")
        if new:
            _fsync_dir(self.folder)
        self._synced_at = time.monotonic()
        return self

    def done(self) -> dict:
        return read(self.path)

    def append(self, row: dict) -> None:
        """Write one row: flushed at once, fsynced every :data:`SYNC_ROWS` rows or :data:`SYNC_S` seconds."""
        line = json.dumps(row, sort_keys=True, allow_nan=False, separators=(",", ":"))
        self._f.write(line + "\n")
        self._f.flush()
        self._unsynced += 1
        if self._unsynced >= SYNC_ROWS or time.monotonic() - self._synced_at >= SYNC_S:
            self.sync()

    def sync(self) -> None:
        """Fsync the rows written so far."""
        if self._f and self._unsynced:
            os.fsync(self._f.fileno())
        self._unsynced = 0
        self._synced_at = time.monotonic()

    def __exit__(self, *exc):
        if self._f:
            try:
                self._f.flush()
                self.sync()
            finally:
                self._f.close()
        if self._lock:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
        return False


# --------------------------------------------------------------------------- the table

def _cell(v):
    if v is None:
        return ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    if isinstance(v, float):
        return repr(v)
    return v


def table(tasks: list[dict], rows: dict, varied: list[str]) -> tuple[list[str], list[list]]:
    """(header, rows) of the CSV: the tasks that have a row, in sweep order."""
    head = ["run", "id", "seed", "sample", "controller"] + list(varied) + ["status", "stop_report", "track_report"]
    summary, tracking, errors, trans, lims = [], [], [], [], []
    body = []
    for i, t in enumerate(tasks):
        r = rows.get(t["id"])
        if r is None:
            continue
        for src, cols in ((r.get("summary", {}), summary), (r.get("limits") or {}, lims),
                          (r.get("tracking", {}), tracking),
                          (r.get("errors", {}), errors), (r.get("transients") or {}, trans)):
            for k in src:
                if k not in cols:
                    cols.append(k)
        body.append((i, t, r))
    head += summary + lims + tracking + errors + trans + ["message"]
    out = []
    for i, t, r in body:
        vals = {**t["plant"], **t["levels"]}
        flat = {**r.get("summary", {}), **(r.get("limits") or {}), **r.get("tracking", {}), **r.get("errors", {}),
                **(r.get("transients") or {})}
        line = [i, t["id"], t["seed"], t["sample"], t["controller"]] + [vals.get(c) for c in varied]
        line += [r["status"], r.get("stop_report") or "", r.get("track_report") or ""]
        line += [flat.get(c) for c in summary + lims + tracking + errors + trans] + [r.get("message", "")]
        out.append([_cell(v) for v in line])
    return head, out


def write_csv(path: Path, tasks: list[dict], rows: dict, varied: list[str]) -> int:
    """Write the table atomically (temporary file, then rename); return the number of rows."""
    head, body = table(tasks, rows, varied)
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(head)
        w.writerows(body)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return len(body)


def write_records(path: Path, records: list[dict]) -> None:
    """A CSV of flat records (the keys of the first one as the header); nothing if there are none."""
    if not records:
        return
    head = list(records[0])
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(head)
        for r in records:
            w.writerow([_cell(r.get(k)) for k in head])
