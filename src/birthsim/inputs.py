"""Files the tools read, checked on the way in: a regular file, of a bounded size, decoded as declared.

Every file a command line names, or a file names in turn (scenarios, sweeps, valve maps,
trajectories, logs, summaries, the sweep's record), is opened here:

- it must be a **regular file**: a device (``/dev/zero`` never ends), a FIFO (its open or its
  read waits for a writer), a folder or a socket is refused before a byte is read.  The file
  is opened with ``O_NONBLOCK`` and checked with ``fstat`` on the descriptor that is then
  read, so a FIFO put in its place between a check and the open cannot hang the tool;
- its **size is capped**, per kind of file (the caps below, each a :class:`Cap` with its
  name, its unit, bytes, and its reason); a file above its cap, or one that grows past it
  while it is read, is refused naming the file, its size and the cap;
- a text file must be **UTF-8 without NUL bytes** (binary content in a text format is one
  line naming the file and the offset of the first bad byte); an NPZ file is checked as a zip
  archive before NumPy reads it, its members' total size (once decompressed) under the cap,
  with no pickled objects.

Each error is one line: :class:`InputFileError` (a ValueError), or the error class the caller
passes (``error=``: ScenarioError, SweepError, ValveMapError, ...), so a command line reports
it as it reports any other bad input.  ``birthsim_codegen.valve_map`` (the map file's own
reader, which cannot import the runtime) applies the same three checks with the valve-map
cap it defines (:data:`VALVE_MAP_MAX` is that cap); ``birthsim_models.params.load_toml``
likewise.  The real-time session and control files are read by
:func:`birthsim.rt.session.read_private` (owner-only files: the same checks, and more).
"""
from __future__ import annotations

import os
import stat
import tomllib
import zipfile
from typing import NamedTuple

import numpy as np

from birthsim_codegen import valve_map as _valve_map_file

__all__ = ["Cap", "InputFileError", "open_checked", "read_bytes", "read_text", "read_toml", "decode_text",
           "load_npz", "npz_bytes_arrays", "SCENARIO_MAX", "SWEEP_MAX", "VALVE_MAP_MAX", "TRAJECTORY_MAX",
           "RUN_LOG_MAX", "SUMMARY_MAX", "TICKLOG_HEADER_MAX", "TICKLOG_BIN_MAX", "TICKLOG_EVENTS_MAX",
           "TICKLOG_REPORT_MAX", "RESULTS_MAX", "GENERATED_MAX"]

KiB, MiB, GiB = 1 << 10, 1 << 20, 1 << 30


class Cap(NamedTuple):
    """The largest file of one kind the tools read: ``name`` (the constant, as messages cite it),
    ``bytes`` (the cap, bytes), ``what`` (the kind of file, as messages name it)."""

    name: str
    bytes: int
    what: str


# The caps (unit: bytes).  Each is far above any file the tools write or the repository holds
# (measured sizes in the comments), and below what would exhaust the memory or the patience of
# the reader that holds the whole file.
SCENARIO_MAX = Cap("SCENARIO_MAX", 1 * MiB, "scenario file")
#   the scenarios/ files are 0.8-1.6 KB; three schedule lists of force.n_periods = 1000 entries (its
#   bound) at 8 characters an entry are 24 KB  [own]
SWEEP_MAX = Cap("SWEEP_MAX", 4 * MiB, "sweep file")
#   the sweeps/ files are 1.1-3.6 KB; an explicit grid axis of RUNS_MAX = 100,000 levels
#   (birthsim.batch.spec) at 24 characters a value is 2.4 MB  [own]
VALVE_MAP_MAX = Cap("VALVE_MAP_MAX", _valve_map_file.MAX_BYTES, "valve map")
#   the map file format's own cap (birthsim_codegen.valve_map.MAX_BYTES, 4 MiB): the largest map
#   the generated code takes (U_MAX x P_MAX = 256 x 128 flows) at 25 characters a value is 0.8 MB;
#   data/valve/ maps are 0.34-0.40 MB
TRAJECTORY_MAX = Cap("TRAJECTORY_MAX", 256 * MiB, "reference file")
#   one sample per 1 ms control period over the longest scenario (scenario.duration <= 3600 s) with
#   the 5 columns t, x_c, y_c, K_pneud1, K_pneud2 is 144 MB in an NPZ of float64, about 250 MB as
#   CSV at 13 significant digits  [own]
RUN_LOG_MAX = Cap("RUN_LOG_MAX", 4 * GiB, "run log (.npz)")
#   birthsim.run's logs are 0.7-1.0 MB each by default (every 10th period, float32); --log-every 1
#   --log-dtype float64 over a 3600 s scenario is 3.6e6 periods x 78 columns x 8 B = 2.2 GB; the
#   reader holds it in memory  [own]
SUMMARY_MAX = Cap("SUMMARY_MAX", 64 * MiB, "summary.json")
#   runs/paper/summary.json is 133 KB for 2 scenarios x 3 controllers  [own]
TICKLOG_HEADER_MAX = Cap("TICKLOG_HEADER_MAX", 16 * MiB, "tick-log header")
#   the loop's header (configuration and provenance) is 8.4 KB  [own]
TICKLOG_BIN_MAX = Cap("TICKLOG_BIN_MAX", 8 * GiB, "tick-log record file")
#   the loop's 77 columns at 1 kHz are 616 B a record, 2.2 GB an hour: a 3.8 h run; the reader
#   (birthsim.rt.ticklog.read) holds the records twice in memory, 16 GB at the cap  [own]
TICKLOG_EVENTS_MAX = Cap("TICKLOG_EVENTS_MAX", 1 * GiB, "tick-log events file")
#   one line per fault, command and state change: 0.7 KB for a quiet 2 s run; the reader holds
#   them all  [own]
TICKLOG_REPORT_MAX = Cap("TICKLOG_REPORT_MAX", 16 * MiB, "tick-log report")
#   the end-of-run report is 1.4 KB  [own]
RESULTS_MAX = Cap("RESULTS_MAX", 2 * GiB, "sweep record (results.jsonl)")
#   one line of 4.8 KB per run (the run's task with its scenario tables, its metrics: gain_grid) for
#   RUNS_MAX = 100,000 runs is 0.5 GB; 4 times that for longer scenarios and more metrics  [own]
GENERATED_MAX = Cap("GENERATED_MAX", 64 * MiB, "generated file")
#   generated/ is 0.58 MB of C and an 88 KB manifest.json; a library's build record is under 1 KB  [own]


class InputFileError(ValueError):
    """A file the tools cannot read: not a regular file, above its cap, not of its declared encoding."""


_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"))


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), f"of mode {stat.S_IFMT(mode):o}")


def _human(n: int) -> str:
    for unit, size in (("GiB", GiB), ("MiB", MiB), ("KiB", KiB)):
        if n >= size and n % size == 0:
            return f"{n // size} {unit}"
    return f"{n} bytes"


def too_large(path, size: int, cap: Cap, what: str = "") -> str:
    """The one line of a file above its cap."""
    return (f"{path}: {size} bytes is above the cap of {_human(cap.bytes)} ({cap.bytes} bytes) for a "
            f"{what or cap.what} (birthsim.inputs.{cap.name})")


def open_checked(path, cap: Cap, error=InputFileError, what: str = ""):
    """``path`` opened for reading in binary (a file object) once it is known to be a regular file of at
    most ``cap.bytes``; ``error`` (one line naming the file and the bound) otherwise."""
    what = what or cap.what
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise error(f"{path}: cannot open the {what}: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{path}: a {what} must be a regular file; this is {_kind(st.st_mode)}")
        if st.st_size > cap.bytes:
            raise error(too_large(path, st.st_size, cap, what))
    except BaseException:
        os.close(fd)
        raise
    return os.fdopen(fd, "rb")


def read_bytes(path, cap: Cap, error=InputFileError, what: str = "") -> bytes:
    """The bytes of the regular file ``path``, at most ``cap.bytes`` of them (see the module's doc)."""
    with open_checked(path, cap, error, what) as f:
        try:
            data = f.read(cap.bytes + 1)
        except OSError as exc:
            raise error(f"{path}: cannot read the {what or cap.what}: {exc.strerror or exc}") from None
    if len(data) > cap.bytes:                    # it grew while it was read
        raise error(too_large(path, len(data), cap, what))
    return data


def decode_text(data: bytes, path, what: str, error=InputFileError) -> str:
    """``data`` as UTF-8 text; ``error`` naming ``path`` and the first bad byte for binary content."""
    nul = data.find(b"\0")
    if nul >= 0:
        raise error(f"{path}: a {what} must be text; this one is binary (a NUL byte at offset {nul})")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: a {what} must be UTF-8 text; byte 0x{data[exc.start]:02x} at offset {exc.start} "
                    f"is not") from None


def read_text(path, cap: Cap, error=InputFileError, what: str = "") -> str:
    """The UTF-8 text of the regular file ``path`` of at most ``cap.bytes``."""
    return decode_text(read_bytes(path, cap, error, what), path, what or cap.what, error)


def read_toml(path, cap: Cap, error=InputFileError, what: str = "") -> tuple[dict, str]:
    """``(tables, text)`` of the TOML file ``path`` (checked as :func:`read_text`); a syntax error is
    ``error`` naming the file and the line."""
    text = read_text(path, cap, error, what)
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: {exc}") from None


def _npz_open(source, path, cap: Cap, error, what: str) -> None:
    """Refuse what is not a zip archive, or one whose members decompress to more than the cap."""
    try:
        with zipfile.ZipFile(source) as zf:
            total = sum(i.file_size for i in zf.infolist())
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise error(f"{path}: not a readable NPZ file ({exc})") from None
    if total > cap.bytes:
        raise error(f"{path}: decompresses to {total} bytes, above the cap of {_human(cap.bytes)} "
                    f"({cap.bytes} bytes) for a {what} (birthsim.inputs.{cap.name})")


def _npz_arrays(source, path, error) -> dict:
    try:
        with np.load(source, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (ValueError, OSError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise error(f"{path}: not a readable NPZ file ({exc})") from None


def npz_bytes_arrays(data: bytes, path, cap: Cap, error=InputFileError, what: str = "") -> dict:
    """The arrays of an NPZ file's bytes ``data`` (read by :func:`read_bytes`), by name; its members' total
    size once decompressed at most ``cap.bytes``; no pickled objects."""
    import io
    _npz_open(io.BytesIO(data), path, cap, error, what or cap.what)
    return _npz_arrays(io.BytesIO(data), path, error)


def load_npz(path, cap: Cap, error=InputFileError, what: str = "") -> dict:
    """The arrays of the NPZ file ``path``, by name (checked as :func:`npz_bytes_arrays`), read through the
    checked descriptor without holding the compressed file in memory."""
    with open_checked(path, cap, error, what) as f:
        _npz_open(f, path, cap, error, what or cap.what)
        f.seek(0)
        return _npz_arrays(f, path, error)
