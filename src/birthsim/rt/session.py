"""Owner-only files of the real-time layer: the link's session file and the loop's control file.

**The link's session.**  The loop opens a session when it starts: it binds its UDP socket,
draws a secret (32 bytes from :mod:`secrets`) and writes the *session file* (JSON:
``format``, ``key`` in hex, ``loop`` and ``rig`` as ``host:port``, ``pid``), readable only
by its owner.  The rig, given the same path, reads the file when it appears or changes
(:class:`Watch`, every :data:`SESSION_POLL`): a new file is a new session -- a new key, a
new peer (the rig's socket is ``connect()``-ed to the loop's address named in the file; the
rig never takes a peer from a datagram), sequence numbers from the start.  The loop removes
the file at its exit, which ends the session on the rig's side (no key: everything is
dropped).  So each loop run is one session, a restarted loop opens a new one, and a
datagram recorded in an earlier session fails the tag check of the next.  Both processes
must run as the same user.

Default path (both ends compute it from the rig's port): ``<private dir>/rig-<port>.session``;
``--session-file PATH`` on both command lines overrides it.

**One owner per rig.**  Before it writes the session file a loop takes an exclusive
advisory lock (``flock``) on the *lock file* beside it (``<session file>.lock``, owner-only,
never removed: removing it would let two loops lock two different files of one name) and
holds it for the session's life; the lock file records the owner's pid, and once its command
channel is open its command port and control file (:meth:`Owner.record`).  A second loop on
the same session file is refused (:class:`SessionBusy`, one line naming the running pid
and its command port).  With ``take_over`` (the loop's ``--take-over``) it ends the first
session explicitly (:func:`acquire`): the old loop is told over its authenticated command
channel (its token from its control file: ``safe``, then ``stop``; it goes SAFE, then STOP,
flushes its log and exits), or, without a command channel, by SIGTERM to the recorded pid
once ``/proc/locks`` shows that this pid, of this user, holds the lock; then the new loop
takes the lock and opens a new session.  A loop that died left no lock (the kernel releases
a ``flock`` with its last descriptor): its successor takes over silently.  A loop removes
the session file only if it is still the one it wrote (:func:`remove`); it holds the lock
until after that.

**The loop's control file** (the command channel's port file) holds the command port, the
loop's pid and the channel's *token* (16 random bytes in hex): a request must carry it
(:mod:`birthsim.rt.command`).  It is written to ``--port-file`` if given, and always to
``<private dir>/loop-<command port>.json``, where ``python -m birthsim.rt.command PORT``
finds it.

**Owner-only files.**  :func:`write_private` creates the file under a temporary name with
``os.open(O_CREAT | O_EXCL | O_NOFOLLOW, 0o600)`` and renames it over the path (a reader
sees the old file or the new one, never half of one); :func:`read_private` refuses a file
that is a symbolic link, not a regular file, owned by another user or readable by group or
others.  The private dir is ``$XDG_RUNTIME_DIR/birthsim`` (a per-user tmpfs on Linux) or
``<tmp>/birthsim-<uid>``, created with mode 0700 and refused if it is anyone else's or open
to group or others.
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import secrets
import signal
import stat
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

FORMAT = "birthsim-session"
KEY_BYTES = 32              # the link's secret: 256 bits, the HMAC-SHA256 key size
TOKEN_BYTES = 16            # the command channel's token: 128 bits
SESSION_POLL = 0.05         # s between the rig's checks of the session file   [own] a new loop waits at most this
MAX_FILE = 4096             # bytes: a session or control file is a few hundred


class SessionError(OSError):
    """A session or control file that is missing, malformed, or not the owner's alone."""


class SessionBusy(SessionError):
    """Another loop holds the rig's session (or did not give it up when asked)."""


def private_dir() -> Path:
    """The per-user folder of the session and control files (created 0700; refused if not private)."""
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    base = Path(runtime) / "birthsim" if runtime and os.path.isdir(runtime) else \
        Path(tempfile.gettempdir()) / f"birthsim-{os.getuid()}"
    try:
        os.mkdir(base, 0o700)
    except FileExistsError:
        pass
    st = os.lstat(base)
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
        raise SessionError(f"{base} must be a folder of user {os.getuid()} with mode 0700 (it is "
                           f"{'a folder' if stat.S_ISDIR(st.st_mode) else 'not a folder'} of user {st.st_uid}, "
                           f"mode {st.st_mode & 0o777:o})")
    return base


def default_session_path(rig_port: int) -> Path:
    return private_dir() / f"rig-{int(rig_port)}.session"


def default_control_path(command_port: int) -> Path:
    return private_dir() / f"loop-{int(command_port)}.json"


def write_private(path, text: str) -> None:
    """Write ``text`` to ``path`` readable by its owner only (mode 0600), atomically (see the module docstring)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _identity(st) -> tuple:
    return (st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size)


def read_private(path) -> tuple[str, tuple]:
    """The text of an owner-only file and its identity (device, inode, mtime, size); SessionError otherwise."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except FileNotFoundError:
        raise SessionError(f"{path} does not exist") from None
    except OSError as exc:
        raise SessionError(f"{path}: cannot open ({exc.strerror}; a symbolic link is refused)") from None
    with os.fdopen(fd, "rb") as f:
        st = os.fstat(f.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise SessionError(f"{path} is not a regular file")
        if st.st_uid != os.getuid():
            raise SessionError(f"{path} belongs to user {st.st_uid}, not to this process's user {os.getuid()}")
        if st.st_mode & 0o077:
            raise SessionError(f"{path} has mode {st.st_mode & 0o777:o}: group or others may access it (need 600)")
        data = f.read(MAX_FILE + 1)
    if len(data) > MAX_FILE:
        raise SessionError(f"{path} is longer than {MAX_FILE} bytes")
    try:
        return data.decode("utf-8"), _identity(st)
    except UnicodeDecodeError:
        raise SessionError(f"{path} is not UTF-8 text") from None


def parse_addr(text: str, what: str) -> tuple[str, int]:
    """``HOST:PORT`` (port 1-65535) as a tuple; ValueError naming ``what``, the value and the bound."""
    host, sep, port = str(text).rpartition(":")
    try:
        p = int(port)
    except ValueError:
        p = None
    if not sep or p is None or not 1 <= p <= 65535:
        raise ValueError(f"{what} {text!r}: expected HOST:PORT with a port in [1, 65535]")
    return host or "127.0.0.1", p


def check_port(port, what: str, lo: int = 0) -> int:
    """A port number in [lo, 65535]; ValueError naming ``what``, the value and the bound."""
    if isinstance(port, bool) or not isinstance(port, int) or not lo <= port <= 65535:
        raise ValueError(f"{what} {port!r} is outside [{lo}, 65535]")
    return port


def _addr_text(addr) -> str:
    return f"{addr[0]}:{addr[1]}"


@dataclass(frozen=True)
class Session:
    """One session of the link: the key and the two fixed addresses."""

    key: bytes
    loop: tuple[str, int]
    rig: tuple[str, int]
    pid: int
    path: Path
    identity: tuple = ()


def create(path, loop_addr, rig_addr) -> Session:
    """Open a session: a fresh key, written with both addresses to the owner-only file ``path``."""
    key = secrets.token_bytes(KEY_BYTES)
    doc = {"format": FORMAT, "version": 1, "key": key.hex(), "loop": _addr_text(loop_addr),
           "rig": _addr_text(rig_addr), "pid": os.getpid()}
    write_private(path, json.dumps(doc) + "\n")
    _, ident = read_private(path)
    return Session(key, tuple(loop_addr), tuple(rig_addr), os.getpid(), Path(path), ident)


def load(path) -> Session:
    """The session in the owner-only file ``path``; SessionError naming what is wrong."""
    text, ident = read_private(path)
    try:
        doc = json.loads(text)
        if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("version") != 1:
            raise ValueError(f"not a {FORMAT} file of version 1")
        key = bytes.fromhex(doc["key"])
        if len(key) != KEY_BYTES:
            raise ValueError(f"key of {len(key)} bytes, expected {KEY_BYTES}")
        loop = parse_addr(doc["loop"], "loop")
        rig = parse_addr(doc["rig"], "rig")
        pid = int(doc.get("pid", 0))
    except (ValueError, KeyError, TypeError) as exc:
        raise SessionError(f"{path}: malformed session file: {exc}") from None
    return Session(key, loop, rig, pid, Path(path), ident)


def remove(s: Session) -> None:
    """Remove the session file if it is still the one ``s`` wrote (ends the session on the rig's side)."""
    try:
        if _identity(os.lstat(s.path))[:2] == s.identity[:2]:
            os.unlink(s.path)
    except OSError:
        pass


class Watch:
    """The rig's view of the session file: :meth:`poll` says when a session starts or ends.

    Parameters
    ----------
    path : str or os.PathLike
        The session file.
    clock : callable
        Seconds (the rig's clock); the file is checked every :data:`SESSION_POLL`.
    """

    def __init__(self, path, clock):
        self.path = Path(path)
        self.clock = clock
        self.session: Session | None = None
        self.error = ""             # the last refusal of the file (reported once per change)
        self._ident = None
        self._next = -float("inf")

    def poll(self):
        """``("start", Session)``, ``("end", None)``, ``("refused", message)`` or None (nothing new)."""
        now = self.clock()
        if now < self._next:
            return None
        self._next = now + SESSION_POLL
        try:
            ident = _identity(os.lstat(self.path))
        except FileNotFoundError:
            ident = None
        except OSError as exc:
            ident = ("error", str(exc))
        if ident == self._ident:
            return None
        self._ident = ident
        if ident is None:
            ended, self.session = self.session, None
            return ("end", None) if ended is not None else None
        try:
            s = load(self.path)
        except SessionError as exc:
            self.session = None
            self.error = str(exc)
            return "refused", self.error
        self.session = s
        return "start", s


# ---------------------------------------------------------------------------- one owner per rig
OWNER_FORMAT = "birthsim-session-owner"
LOCK_SUFFIX = ".lock"
LOCK_POLL = 0.02            # s between checks of a lock being given up   [own] well below the waits it serves


def lock_path(session_path) -> Path:
    """The lock file of a session file: ``<session file>.lock`` beside it."""
    p = Path(session_path)
    return p.with_name(p.name + LOCK_SUFFIX)


class Owner:
    """This process's exclusive lock on a session's lock file, held until :meth:`release` (or its exit).

    ``took_over``: what :func:`acquire` ended to get it (``{"pid", "command_port", "how"}``), or None.
    """

    def __init__(self, path: Path, fd: int, took_over=None):
        self.path = path
        self._fd = fd
        self.took_over = took_over
        self.info: dict = {}

    @property
    def held(self) -> bool:
        return self._fd is not None

    def record(self, **info) -> None:
        """Write the owner's pid and ``info`` (``command_port``, ``control_file``) into the lock file."""
        if self._fd is None:
            return
        self.info.update(info)
        data = (json.dumps({"format": OWNER_FORMAT, "pid": os.getpid(), **self.info}) + "\n").encode()
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, data, 0)

    def release(self) -> None:
        """Clear the record and give the lock up (closing the descriptor releases the ``flock``)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            os.ftruncate(fd, 0)
        except OSError:
            pass
        os.close(fd)


def _open_lock(path: Path) -> int:
    """The lock file, created owner-only if missing; refused if it is a link, not regular, or not private."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    except OSError as exc:
        raise SessionError(f"{path}: cannot open the session's lock file ({exc.strerror}; a symbolic link is "
                           f"refused)") from None
    st = os.fstat(fd)
    why = ("is not a regular file" if not stat.S_ISREG(st.st_mode) else
           f"belongs to user {st.st_uid}, not to this process's user {os.getuid()}" if st.st_uid != os.getuid() else
           f"has mode {st.st_mode & 0o777:o}: group or others may access it (need 600)" if st.st_mode & 0o077 else "")
    if why:
        os.close(fd)
        raise SessionError(f"{path} {why}")
    return fd


def _try_lock(fd: int) -> bool:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except OSError as exc:
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return False
        raise


def _owner_info(fd: int) -> dict:
    """What the lock's holder recorded (``{}`` if nothing readable yet: it is starting)."""
    try:
        doc = json.loads(os.pread(fd, MAX_FILE, 0).decode("utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(doc, dict) or doc.get("format") != OWNER_FORMAT:
        return {}
    pid, port = doc.get("pid"), doc.get("command_port", "?")
    return {"pid": pid if isinstance(pid, int) and pid > 0 else None,
            "command_port": port if port is None or (isinstance(port, int) and 1 <= port <= 65535) else "?",
            "control_file": doc.get("control_file") if isinstance(doc.get("control_file"), str) else None}


def _who(info: dict) -> str:
    pid = info.get("pid")
    port = info.get("command_port", "?")
    ports = ("no command channel" if port is None else "command port not recorded yet" if port == "?" else
             f"command port {port}")
    return f"the loop of pid {pid if pid else '?'} ({ports})"


def holds_lock(pid: int, fd: int) -> bool:
    """Linux: ``/proc/locks`` shows process ``pid``, of this user, holding a ``flock`` on the file of ``fd``."""
    st = os.fstat(fd)
    try:
        with open("/proc/locks") as f:
            lines = f.read(1 << 20).splitlines()
        with open(f"/proc/{int(pid)}/status") as f:
            uid = next((int(ln.split()[1]) for ln in f if ln.startswith("Uid:")), -1)
    except (OSError, ValueError):
        return False
    if uid != os.getuid():
        return False
    for ln in lines:
        w = ln.split()
        if "->" in w or len(w) < 6 or w[1] != "FLOCK":        # "->": a waiter, not a holder
            continue
        try:
            maj, mnr, ino = w[5].split(":")
            if (int(w[4]) == pid and int(ino) == st.st_ino and int(maj, 16) == os.major(st.st_dev)
                    and int(mnr, 16) == os.minor(st.st_dev)):
                return True
        except ValueError:
            continue
    return False


def _ask_to_stop(info: dict, reply_timeout: float) -> bool:
    """``safe`` then ``stop`` on the old loop's command channel, with the token of its control file."""
    from . import command                  # command imports this module
    port, ctl, pid = info.get("command_port"), info.get("control_file"), info.get("pid")
    if not isinstance(port, int) or not ctl:
        return False
    try:
        doc = json.loads(read_private(ctl)[0])
        if doc.get("pid") != pid or doc.get("command_port") != port:
            return False                   # not that loop's control file (any more)
        token = str(doc["token"])
        by = f"take-over by pid {os.getpid()}"
        command.request(port, {"cmd": "safe", "by": by}, reply_timeout, token=token)
        return bool(command.request(port, {"cmd": "stop", "by": by}, reply_timeout, token=token).get("ok"))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def acquire(session_path, take_over: bool = False, wait: float = 10.0, reply_timeout: float = 2.0) -> Owner:
    """The exclusive lock of ``session_path``'s session (module docstring, "One owner per rig").

    Parameters
    ----------
    session_path : str or os.PathLike
        The session file (its lock file is :func:`lock_path`).
    take_over : bool
        If another loop holds it: end that loop's session (``safe`` and ``stop`` on its
        command channel, else SIGTERM to its verified pid) and wait for its lock.
    wait : float
        s to wait for the old loop to give the lock up after each way of asking.
    reply_timeout : float
        s to wait for each reply of the old loop's command channel.

    Raises
    ------
    SessionBusy
        Another loop holds it (without ``take_over``), or did not give it up within ``wait``.
    SessionError
        The lock file is unusable (a link, another user's, open to others).
    """
    path = lock_path(session_path)
    fd = _open_lock(path)
    try:
        if _try_lock(fd):
            owner = Owner(path, fd)
            owner.record()
            return owner
        info = _owner_info(fd)
        if not take_over:
            raise SessionBusy(f"the rig of {session_path} is in use by {_who(info)}: stop that loop, or start "
                              f"this one with --take-over")
        pid = info.get("pid")
        ways = [("its command channel", lambda: _ask_to_stop(info, reply_timeout)),
                ("SIGTERM", lambda: bool(pid) and holds_lock(pid, fd) and _kill(pid))]
        tried = []
        for how, tell in ways:
            if not tell():
                continue
            tried.append(how)
            t_end = time.monotonic() + wait
            while time.monotonic() < t_end:
                if _try_lock(fd):
                    owner = Owner(path, fd, {"pid": pid, "command_port": info.get("command_port"), "how": how})
                    owner.record()
                    return owner
                time.sleep(LOCK_POLL)
        if not tried:
            raise SessionBusy(f"cannot take over the rig of {session_path} from {_who(info)}: no reply on its "
                              f"command channel, and /proc/locks does not show that pid of this user holding "
                              f"{path}")
        raise SessionBusy(f"{_who(info)} still holds the rig of {session_path} {wait:g} s after "
                          f"{' and '.join(tried)} asked it to stop")
    except BaseException:
        os.close(fd)
        raise


def _kill(pid: int) -> bool:
    try:
        os.kill(pid, signal.SIGTERM)
        return True
    except OSError:
        return False


def new_token() -> str:
    return secrets.token_hex(TOKEN_BYTES)
