"""Tick logs of the real-time loop and rig: fixed-width binary records, written as they happen.

A log named ``BASE`` is three files:

- ``BASE.json``: the header, written once at opening (``format``, ``version``, ``dtype``
  = ``"<f8"``, ``columns`` (names), ``units``, ``row_bytes``, ``meta``: the configuration
  and provenance of the run);
- ``BASE.bin``: the records, ``len(columns)`` little-endian float64 each, appended in
  blocks and flushed to the OS at least every ``flush_interval`` (0.1 s by default), so a
  crash of the process loses at most that much; a helper thread fsyncs every
  ``fsync_interval`` (1 s) against a crash of the machine;
- ``BASE.events.jsonl``: one JSON object per line (faults with their cause, accepted and
  refused commands, state changes), flushed with the records.  **Units**: an event with a
  numeric field carries ``units``, a map from each numeric field's path (``t``, ``pos``,
  ``reply.applied.K_clx``: nested objects joined by dots) to its unit, ``"-"`` for counts,
  indices and other pure numbers, e.g.
  ``{"t": 1.05, "k": 1050, "event": "arm", "pos": [0.351, -0.004], ..., "duration": 0.5,
  "units": {"t": "s", "k": "-", "pos": "m", "target": "m", "K_from": "N/m", "K_to": "N/m",
  "duration": "s"}}``.  One table gives them by field name (:data:`EVENT_UNITS`, then the
  loop's command and schedule fields of ``models/layout.py``, then ``"-"`` under the count
  tables of :data:`COUNT_TABLES`); a numeric field it does not know is written with unit
  ``"?"`` (the tests look for it, :func:`missing_units`; a refused request's unknown fields,
  as the sender wrote them, keep their ``"?"``).

A partial last record (the process died mid-write) is ignored by :func:`read`.

An existing log is never overwritten: a writer refuses a base name any of whose files
exists (:class:`LogExistsError`, e.g. the log of a run that crashed, kept for its
post-mortem), and claims the base by creating ``BASE.bin`` exclusively.

At exit the loop and the rig add ``BASE.report.json`` (:func:`write_report`).

``read(path) -> dict`` of column name -> 1-D numpy array; ``read_meta``, ``read_events``,
``read_report``.  The ``path`` every function takes is the log: its base name ``BASE`` or any
of its files (:func:`base_path`).
``to_npz(path, out)`` writes the columns plus ``__meta__`` and ``__events__`` (JSON text)
to one ``.npz``::

    python -m birthsim.rtlog runs/loop/run1 --npz run1.npz
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import threading
import time
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .. import inputs

FORMAT = "birthsim-rtlog"
VERSION = 1
DTYPE = "<f8"

log = logging.getLogger(__name__)


# The unit of each numeric event field, by its name, wherever it appears (the loop's, the C engine's and the
# rig's events; status replies included).  Counts, indices, ports and pids are "-".
EVENT_UNITS = {
    "t": "s", "k": "-", "count": "-", "samples": "-", "offset_pa": "Pa", "pos": "m", "target": "m",
    "K_from": "N/m", "K_to": "N/m", "duration": "s", "rate_hz": "Hz", "command_port": "-", "pid": "-",
    "exit_status": "-", "seconds": "s", "integrated": "s", "overruns": "-", "id": "-", "local_port": "-",
    "port": "-", "protocol_version": "-", "seq": "-", "ticks": "-", "duration_s": "s", "missed_deadlines": "-",
    "late_over_period": "-", "rx": "-", "tx": "-", "socket_errors": "-", "rows_written": "-", "messages_lost": "-",
    "cylinder": "-", "position": "m", "F_hat_x": "N", "F_hat_y": "N",
}
# objects whose numeric members are all counts (by kind): a status reply's counters, a report's
COUNT_TABLES = frozenset({"faults", "packet_errors", "rx_dropped", "rx_errors", "commands", "dropped", "guard"})
_LAYOUT_UNITS: dict | None = None


def _unit(name: str, parent: str | None) -> str:
    global _LAYOUT_UNITS
    if parent in COUNT_TABLES:
        return "-"
    if name in EVENT_UNITS:
        return EVENT_UNITS[name]
    if _LAYOUT_UNITS is None:              # the command's values and the schedule (K_clx, x, K_pneud1, ...)
        from birthsim_models import layout as L
        _LAYOUT_UNITS = {e.name: e.unit for lay in (L.SCHED, L.TICK_CMD) for e in lay.elements}
    return _LAYOUT_UNITS.get(name, "?")


def _numeric(v) -> bool:
    if isinstance(v, (bool, np.bool_)) or v is None:
        return False
    if isinstance(v, (int, float, np.integer, np.floating)):
        return True
    if isinstance(v, np.ndarray):
        return v.dtype.kind in "iuf" and v.size > 0
    if isinstance(v, (list, tuple)) and v:
        return all(_numeric(x) for x in v)
    return False


def event_units(fields: dict, _prefix: str = "", _parent: str | None = None) -> dict:
    """``{path: unit}`` of every numeric field of an event (nested objects as ``a.b``); see the module docstring."""
    out = {}
    for key, v in fields.items():
        if key == "units":
            continue
        if isinstance(v, dict):
            out.update(event_units(v, f"{_prefix}{key}.", key))
        elif _numeric(v):
            out[f"{_prefix}{key}"] = _unit(key, _parent)
    return out


def missing_units(events) -> list:
    """``(event, path)`` of every numeric event field without a known unit (an events list as :func:`read_events`
    gives it): empty when each number of the log says its unit.  A refused request's own fields are the
    sender's (``K_clq=1``): their ``"?"`` is not missing."""
    out = []
    for e in events:
        units = e.get("units", {})
        refused = isinstance(e.get("reply"), dict) and not e["reply"].get("ok")
        for path in event_units(e):
            if units.get(path, "?") == "?" and not (refused and path.startswith("request.")):
                out.append((e.get("event"), path))
    return out


def base_path(path) -> Path:
    """The base name ``BASE`` of a log, from the base itself or any of its files.

    Parameters
    ----------
    path : str or os.PathLike
        ``BASE`` or ``BASE.bin``, ``BASE.json``, ``BASE.events.jsonl``, ``BASE.report.json``,
        ``BASE.npz``.

    Returns
    -------
    pathlib.Path
        ``BASE``, to which the writer and the readers append the suffixes.
    """
    p = Path(path)
    for suffix in (".bin", ".json", ".events.jsonl", ".report.json", ".npz"):
        if p.name.endswith(suffix):
            return p.with_name(p.name[: -len(suffix)])
    return p


def write_atomic(path, text: str) -> None:
    """Write ``text`` to ``path`` through ``path.tmp`` and an atomic replace: no reader sees it half-written.

    Parameters
    ----------
    path : str or os.PathLike
        The file (a log's header, a port file a supervising process waits for).
    text : str
        Its contents.
    """
    tmp = Path(f"{path}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _file(base: Path, suffix: str) -> Path:
    """The file ``BASE`` + ``suffix`` of the log whose base name is ``base``."""
    return base.with_name(base.name + suffix)


SUFFIXES = (".bin", ".json", ".events.jsonl", ".report.json")


class LogExistsError(FileExistsError):
    """A log base name that an earlier run's log already uses."""


def check_new(path) -> Path:
    """The base name of a log about to be written; LogExistsError if a file of it exists, OSError if its
    folder cannot be made (a regular file on the way)."""
    base = base_path(path)
    found = [_file(base, s) for s in SUFFIXES if os.path.lexists(_file(base, s))]
    if found:
        raise LogExistsError(f"--log {base}: {found[0]} exists (an earlier run's log is never overwritten): "
                             f"choose another base name or move that log away")
    try:
        base.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        from ..errors import why_not_a_folder
        raise OSError(f"--log {base}: cannot create its folder: {why_not_a_folder(base.parent, exc)}") from None
    return base


class Throttle:
    """Rate limit of repetitive events: per kind, the first at once, then at most one per ``interval``
    carrying the count since the last one reported (a flood must not flood the log too).

    Parameters
    ----------
    interval : float
        s between two reports of one kind.
    """

    def __init__(self, interval: float = 1.0):
        self.interval = float(interval)
        self._next: dict = {}
        self._n: dict = {}

    def __call__(self, kind: str, now: float) -> int:
        """Count one occurrence; the number to report now (0: stay quiet)."""
        n = self._n.get(kind, 0) + 1
        if now >= self._next.get(kind, -math.inf):
            self._n[kind] = 0
            self._next[kind] = now + self.interval
            return n
        self._n[kind] = n
        return 0


class Writer:
    """Appends fixed-width float64 records; see the module docstring for the files.

    ``columns`` is a sequence of ``(name, unit)``.  Fill a record with :meth:`row` (a
    sequence of floats) or write into the view :meth:`next_row` returns; call
    :meth:`tick` once per period (it flushes when ``flush_interval`` has passed).

    Parameters
    ----------
    base : str or os.PathLike
        The log's base name (or any of its files, see :func:`base_path`); folders are created.
    columns : sequence of (str, str)
        Column names and units; names must be unique.
    meta : dict, optional
        The run's configuration and provenance, stored in the header.
    flush_interval : float
        s between flushes to the OS (the most a crash of the process loses).
    fsync_interval : float
        s between fsyncs by a helper thread (0: none).
    capacity : int, optional
        Records buffered between flushes (default 256).
    clock : callable
        Time source of ``flush_interval`` (s).
    """

    def __init__(self, base, columns: Sequence[tuple[str, str]], meta: dict | None = None,
                 flush_interval: float = 0.1, fsync_interval: float = 1.0, capacity: int | None = None,
                 clock=time.monotonic):
        self.base = check_new(base)
        names = [c[0] for c in columns]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate column names in log {self.base}")
        self.columns = names
        self.index = {n: i for i, n in enumerate(names)}
        self.width = len(names)
        self.flush_interval = float(flush_interval)
        self._clock = clock
        header = {"format": FORMAT, "version": VERSION, "dtype": DTYPE, "columns": names,
                  "units": [c[1] for c in columns], "row_bytes": 8 * self.width,
                  "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "meta": meta or {}}
        try:
            self._bin = open(_file(self.base, ".bin"), "xb")          # claims the base name (exclusive)
        except FileExistsError:
            raise LogExistsError(f"--log {self.base}: {self.base}.bin appeared meanwhile: not overwritten") from None
        write_atomic(_file(self.base, ".json"), json.dumps(header, indent=1, default=str))
        self._ev = open(_file(self.base, ".events.jsonl"), "x")
        # at least one flush interval of records at 1 kHz, doubled
        self._cap = capacity or 256
        self._buf = np.full((self._cap, self.width), np.nan)
        self._n = 0
        self._events: list[str] = []
        self.rows_written = 0
        self._last_flush = clock()
        self._closed = False
        self._stop = threading.Event()
        self._syncer = None
        if fsync_interval and fsync_interval > 0:
            self._syncer = threading.Thread(target=self._sync_loop,
                                            args=(float(fsync_interval), (self._bin.fileno(), self._ev.fileno())),
                                            name=f"fsync {self.base.name}", daemon=True)
            self._syncer.start()

    def next_row(self) -> np.ndarray:
        """A view of the next record (pre-filled with NaN); it is committed immediately."""
        if self._n == self._cap:
            self.flush()
        r = self._buf[self._n]
        r[:] = np.nan
        self._n += 1
        return r

    def row(self, values: Iterable[float]) -> None:
        if self._n == self._cap:
            self.flush()
        self._buf[self._n] = values
        self._n += 1

    def event(self, **fields) -> None:
        """One event (JSON), with the ``units`` of its numeric fields (:func:`event_units`)."""
        units = event_units(fields)
        if units:
            fields["units"] = units
        self._events.append(json.dumps(fields, default=_json_default))

    def tick(self, now: float | None = None) -> bool:
        """Flush if ``flush_interval`` has passed since the last flush; True if it flushed."""
        now = self._clock() if now is None else now
        if now - self._last_flush >= self.flush_interval:
            self.flush(now)
            return True
        return False

    def flush(self, now: float | None = None) -> None:
        """Hand the buffered records and events to the OS (the writer's thread only)."""
        if self._closed:
            return
        if self._n:
            self._bin.write(self._buf[: self._n].astype(DTYPE, copy=False).tobytes())
            self.rows_written += self._n
            self._n = 0
        self._bin.flush()
        if self._events:
            self._ev.write("\n".join(self._events) + "\n")
            self._events.clear()
        self._ev.flush()
        self._last_flush = self._clock() if now is None else now

    def _sync_loop(self, interval, fds):
        # No lock: fsync may run while the writer's thread writes (the kernel orders them);
        # close() stops and joins this thread before it closes the files.
        while not self._stop.wait(interval):
            for fd in fds:
                try:
                    os.fsync(fd)
                except OSError:
                    pass

    def close(self) -> None:
        if self._closed:
            return
        self.flush()
        self._stop.set()
        if self._syncer is not None:
            self._syncer.join(timeout=5.0)
        for f in (self._bin, self._ev):
            try:
                f.flush()
                os.fsync(f.fileno())
            except (OSError, ValueError):
                pass
            f.close()
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


def read_meta(path) -> dict:
    """The header ``BASE.json`` of the log ``path``, checked for this format and version.

    Returns
    -------
    dict
        ``format``, ``version``, ``dtype``, ``columns``, ``units``, ``row_bytes``, ``created``, ``meta``.

    Raises
    ------
    ValueError
        The file is not a tick-log header, or of another format version.
    """
    base = base_path(path)
    header = json.loads(inputs.read_text(_file(base, ".json"), inputs.TICKLOG_HEADER_MAX))
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(f"{base}.json is not a {FORMAT} header")
    if header.get("version") != VERSION:
        raise ValueError(f"{base}.json: log format version {header.get('version')}, this reader reads {VERSION}")
    return header


def read(path) -> dict[str, np.ndarray]:
    """The records of the log ``path``, by column; a partial last record is dropped.

    Returns
    -------
    dict of str to ndarray
        Column name -> 1-D float64 array, one entry per record.
    """
    base = base_path(path)
    header = read_meta(base)
    cols = header.get("columns")
    if not (isinstance(cols, list) and cols and all(isinstance(c, str) for c in cols)) or header.get("dtype") != DTYPE:
        raise ValueError(f"{base}.json: malformed header (columns must be a list of names, dtype {DTYPE!r})")
    width = len(cols)
    with inputs.open_checked(_file(base, ".bin"), inputs.TICKLOG_BIN_MAX) as f:     # a regular file, capped
        raw = np.fromfile(f, dtype=DTYPE)
    n = raw.size // width
    data = raw[: n * width].reshape(n, width)
    return {name: data[:, i].copy() for i, name in enumerate(header["columns"])}


def read_events(path) -> list[dict]:
    """The events ``BASE.events.jsonl`` of the log ``path``, in order, up to a line cut by a crash.

    Returns
    -------
    list of dict
        One dict per event; empty if the log has no events file.
    """
    out = []
    p = _file(base_path(path), ".events.jsonl")
    if not p.exists():
        return out
    for line in inputs.read_text(p, inputs.TICKLOG_EVENTS_MAX).splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:      # a line cut by a crash
            break
    return out


def read_report(path) -> dict | None:
    """The end-of-run report ``BASE.report.json`` of the log ``path`` (see :func:`write_report`).

    Returns
    -------
    dict or None
        The report, or None if the run wrote none (it is still running, or it crashed).
    """
    p = _file(base_path(path), ".report.json")
    return json.loads(inputs.read_text(p, inputs.TICKLOG_REPORT_MAX)) if p.exists() else None


def write_report(path, report: dict) -> Path:
    """Write a run's end-of-run report as ``BASE.report.json`` (what :func:`read_report` reads).

    Parameters
    ----------
    path : str or os.PathLike
        The log (see the module docstring).
    report : dict
        The report; values JSON cannot encode are written as their ``str``.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    p = _file(base_path(path), ".report.json")
    p.write_text(json.dumps(report, indent=1, default=str))
    return p


def to_npz(path, out=None) -> Path:
    """Write the columns, ``__meta__`` and ``__events__`` (JSON strings) to one .npz.

    Parameters
    ----------
    path : str or os.PathLike
        The log (see the module docstring).
    out : str or os.PathLike, optional
        The .npz to write (default ``BASE.npz``).

    Returns
    -------
    pathlib.Path
        The file written.
    """
    base = base_path(path)
    out = Path(out) if out is not None else _file(base, ".npz")
    cols = read(base)
    np.savez(out, **cols, __meta__=np.array(json.dumps(read_meta(base))),
             __events__=np.array(json.dumps(read_events(base))))
    return out


def main(argv=None):
    """Command line: print a log's size, events and meta keys; with ``--npz``, convert it.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).
    """
    ap = argparse.ArgumentParser(prog="python -m birthsim.rtlog", description=__doc__.split("\n\n")[0])
    ap.add_argument("log", help="log base name (or any of its files)")
    ap.add_argument("--npz", nargs="?", const="", default=None, help="write a .npz (default: BASE.npz)")
    a = ap.parse_args(argv)
    try:
        cols = read(a.log)
        meta = read_meta(a.log)
        n = len(next(iter(cols.values()))) if cols else 0
        print(f"{base_path(a.log)}: {n} records x {len(cols)} columns; {len(read_events(a.log))} events; "
              f"meta keys {sorted(meta.get('meta', {}))}")
        if a.npz is not None:
            print(f"wrote {to_npz(a.log, a.npz or None)}")
    except (OSError, ValueError, KeyError, TypeError) as exc:     # a missing, truncated or foreign log
        print(f"error: {a.log}: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
