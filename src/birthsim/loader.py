"""Load the generated functions: the compiled library through ctypes, or CasADi.

``birthsim.load()`` returns a :class:`Library` whose attributes are the functions listed
in ``generated/manifest.json``.  Each takes numpy arrays as keyword arguments named as
in the manifest (``p``, the parameter vector, may be left out: defaults; so may
``valve_map``, the packed servovalve map of the functions that read one: the synthesized
map; give ``valve_map=birthsim.valve_maps.load(FILE)`` or its ``.vector`` for another) and
returns a dense numpy array, or a :class:`Outputs` (attribute and key access) when it has
several outputs.  Shapes follow the manifest: an n x 1 entry is a 1-D array of length n, a
scalar a 0-D array, a matrix 2-D (column-major on the C side, handled here).

``load(generated=False)`` evaluates the same functions from the symbolic models through
CasADi (needs CasADi and the sources); ``load()`` needs neither.

The compiled path refuses a library whose content hash does not match the manifest, a
library file whose SHA-256 is not its build record's (checked before ``dlopen``: a
truncated or replaced ``.so`` is refused, not a crash), a ``generated/`` whose files do not
match the hashes the manifest records (an edited ``birthsim_gen.c``), a manifest that does
not match the current sources, and a missing or malformed manifest: it names what to run.

``lib.driver`` (compiled path only) is the closed-loop C driver of
``generated/birthsim_sim.h`` -- :meth:`Driver.simulate` and :meth:`Driver.plant_advance`
-- with every buffer checked against the manifest's layouts.  Nothing else in the
runtime calls the library's symbols directly.

Thread safety: each compiled function owns its input/output buffers and work space
(allocated once, at load time), so one call at a time per function; a lock serialises
concurrent calls from several threads.  Separate processes (sweep workers) each load
their own library and share nothing.
"""
from __future__ import annotations

import ctypes
import json
import logging
import threading
from pathlib import Path

import numpy as np

from birthsim_codegen import provenance
from birthsim_models import params as _params
from birthsim_models import valve_data as _valve_data

from . import inputs as _inputs, valve_maps as _valve

log = logging.getLogger(__name__)


class StaleLibraryError(RuntimeError):
    """The generated code or the compiled library does not match the sources."""


class EvaluationError(RuntimeError):
    """A generated function returned a nonzero status."""


class Outputs(dict):
    """Several outputs by name: ``out.C1`` or ``out["C1"]``."""

    def __getattr__(self, name):
        try:
            return self[name]
        except KeyError:
            raise AttributeError(name) from None


# the manifest's top-level entries the loader reads, and their JSON types
MANIFEST_KEYS = {"content_hash": str, "valve_map": dict, "params": list, "layouts": dict, "controllers": list,
                 "files": dict, "functions": list}


def read_manifest(path: Path = provenance.MANIFEST) -> dict:
    """The manifest of a generated folder; StaleLibraryError (naming what to run) if it is missing or malformed."""
    if not Path(path).exists():
        raise StaleLibraryError(f"{path} does not exist: run `make codegen`")
    try:
        m = json.loads(_inputs.read_text(path, _inputs.GENERATED_MAX, what="manifest"))   # a regular file, capped
    except _inputs.InputFileError as exc:
        raise StaleLibraryError(f"{exc}: run `make codegen`") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise StaleLibraryError(f"{path} is not a readable manifest ({exc}): run `make codegen`") from None
    if not isinstance(m, dict):
        raise StaleLibraryError(f"{path} is not a manifest (a JSON {type(m).__name__}, not an object): "
                                f"run `make codegen`")
    for key, kind in MANIFEST_KEYS.items():
        if not isinstance(m.get(key), kind):
            raise StaleLibraryError(f"{path} is malformed ({key!r} missing or not a {kind.__name__}): "
                                    f"run `make codegen`")
    return m


def check_library_file(path: Path, manifest: dict) -> None:
    """Refuse a compiled library that is not the one its build record describes, before it is loaded.

    The build record (:func:`birthsim_codegen.provenance.library_record_path`) holds the
    content hash it was built from and the file's SHA-256: a truncated, replaced or
    foreign file is refused here instead of crashing the process in ``dlopen``.
    """
    rec_path = provenance.library_record_path(path)
    if not rec_path.exists():
        raise StaleLibraryError(f"{path} has no build record {rec_path.name}: run `make codegen`")
    try:
        rec = json.loads(_inputs.read_text(rec_path, _inputs.GENERATED_MAX, what="build record"))
        want, digest = rec["content_hash"], rec["sha256"]
    except _inputs.InputFileError as exc:
        raise StaleLibraryError(f"{exc}: run `make codegen`") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise StaleLibraryError(f"{rec_path} is not a build record ({exc}): run `make codegen`") from None
    if want != manifest["content_hash"]:
        raise StaleLibraryError(f"{path} was built from other sources than generated/: run `make codegen`")
    if provenance.file_sha256(path) != digest:
        raise StaleLibraryError(f"{path} differs from the library that was built (its SHA-256 is not the build "
                                f"record's: truncated or replaced): run `make codegen`")


VALVE_MAP = "valve_map"          # the input name of the packed map (birthsim_models.valve_data)


class _Defaults:
    """The inputs that may be left out: ``p`` (the parameter table's defaults) and ``valve_map``
    (the synthesized map, read when first needed)."""

    def __init__(self, p: np.ndarray):
        self.p = p
        self._map = None

    def __contains__(self, name):
        return name in ("p", VALVE_MAP)

    def __getitem__(self, name):
        if name == "p":
            return self.p
        if self._map is None:               # read once per library: a call stays cheap
            self._map = _valve.default().vector
        return self._map


def valve_map_vector(value, what: str = VALVE_MAP) -> np.ndarray:
    """A packed map from a :class:`birthsim.valve_maps.ValveMap`, a path, or a vector (checked: the C trusts it)."""
    if isinstance(value, _valve.ValveMap):
        return value.vector
    if isinstance(value, (str, Path)):
        return _valve.load(value).vector
    try:
        a = np.asarray(value, dtype=float)
        return _valve_data.check_packed(a if a.flags.c_contiguous else np.ascontiguousarray(a), what)
    except _valve_data.ValveMapError as exc:
        raise ValueError(str(exc)) from None


def _shape_out(shape):
    r, c = shape
    if c == 1:
        return () if r == 1 else (r,)
    return (r, c)


class _Function:
    """One function: argument checking and conversion shared by both back ends."""

    def __init__(self, entry: dict, defaults: _Defaults):
        self.name = entry["name"]
        self.doc = entry.get("doc", "")
        self.inputs = [(i["name"], tuple(i["shape"])) for i in entry["inputs"]]
        self.outputs = [(o["name"], tuple(o["shape"])) for o in entry["outputs"]]
        self._defaults = defaults
        self.__doc__ = f"{self.name}({', '.join(n for n, _ in self.inputs)}) -> " \
                       f"{', '.join(n for n, _ in self.outputs)}: {self.doc} (eqs. {entry.get('equations', '-')})"

    def _args(self, kwargs) -> list[np.ndarray]:
        unknown = set(kwargs) - {n for n, _ in self.inputs}
        if unknown:
            raise TypeError(f"{self.name}() got unknown input(s) {sorted(unknown)}; "
                            f"inputs are {[n for n, _ in self.inputs]}")
        out = []
        for name, (r, c) in self.inputs:
            if name not in kwargs:
                if name in self._defaults:
                    out.append(self._defaults[name])
                    continue
                raise TypeError(f"{self.name}() missing input {name!r} (shape {r}x{c})")
            if name == VALVE_MAP:
                out.append(valve_map_vector(kwargs[name], f"{self.name}(): input {name!r}"))
                continue
            a = np.asarray(kwargs[name], dtype=float)
            if a.size != r * c:
                raise ValueError(f"{self.name}(): input {name!r} has {a.size} entries, expected {r}x{c}")
            if a.ndim == 2 and a.shape != (r, c):
                raise ValueError(f"{self.name}(): input {name!r} has shape {a.shape}, expected {(r, c)}")
            out.append(np.ascontiguousarray(a.reshape(-1, order="F") if a.ndim == 2 else a.reshape(-1)))
        return out

    def _pack(self, flat: list[np.ndarray]):
        res = [f.reshape(shape[::-1]).T.copy() if len(shape) == 2 else f.reshape(shape)
               for f, shape in ((f, _shape_out(s)) for f, (_, s) in zip(flat, self.outputs, strict=True))]
        if len(res) == 1:
            return res[0]
        return Outputs({n: r for (n, _), r in zip(self.outputs, res, strict=True)})

    def __call__(self, **kwargs):
        return self._pack(self._eval(self._args(kwargs)))

    def batch(self, **kwargs):
        """Evaluate n times in one call: an input given with one more (leading) axis than
        its plain shape -- (n,) for a scalar, (n, r) for an r-vector, (n, r, c) for a
        matrix -- varies per call; one given with its plain shape is shared (e.g. ``p``).

        ``valve_map`` is shared (a map, a path or a packed vector) or per call (an
        n x N array of packed vectors).  Returns arrays (or Outputs) with a leading axis n.
        One foreign call in all.
        """
        unknown = set(kwargs) - {n_ for n_, _ in self.inputs}
        if unknown:
            raise TypeError(f"{self.name}.batch() got unknown input(s) {sorted(unknown)}")
        n = None
        per_call = {}
        for name, (r, c) in self.inputs:
            if name not in kwargs:
                continue
            if name == VALVE_MAP and not (isinstance(kwargs[name], np.ndarray) and kwargs[name].ndim == 2):
                continue                                       # one map shared by the whole batch
            a = np.asarray(kwargs[name], dtype=float)
            plain_ndim = 0 if r * c == 1 else (1 if c == 1 else 2)
            if a.ndim == plain_ndim + 1:
                if a.size != a.shape[0] * r * c:
                    raise ValueError(f"{self.name}.batch(): input {name!r} of shape {a.shape} is neither "
                                     f"{r}x{c} nor n x {r}x{c}")
                if n is not None and a.shape[0] != n:
                    raise ValueError(f"{self.name}.batch(): input {name!r} has {a.shape[0]} rows, others {n}")
                n = a.shape[0]
                per_call[name] = True
        if n is None:
            raise ValueError(f"{self.name}.batch(): no input has a leading batch axis")
        shared = {k: v for k, v in kwargs.items() if k not in per_call}
        flat = []
        for name, (r, c) in self.inputs:
            if name in per_call and name == VALVE_MAP:
                a = np.ascontiguousarray(kwargs[name], dtype=float)
                for k in range(n):
                    valve_map_vector(a[k], f"{self.name}.batch(): input {name!r}[{k}]")
                flat.append((a, r * c))
            elif name in per_call:
                a = np.asarray(kwargs[name], dtype=float).reshape(n, -1) if c == 1 else \
                    np.asarray(kwargs[name], dtype=float).reshape(n, r, c).transpose(0, 2, 1).reshape(n, -1)
                flat.append((np.ascontiguousarray(a), r * c))
            else:
                flat.append((self._shared_arg(name, shared), 0))
        outs = self._eval_batch(n, flat)
        res = []
        for o, (_, shape) in zip(outs, self.outputs, strict=True):
            s = _shape_out(shape)
            res.append(o.reshape(n, shape[1], shape[0]).transpose(0, 2, 1) if len(s) == 2 else o.reshape((n,) + s))
        if len(res) == 1:
            return res[0]
        return Outputs({n_: r for (n_, _), r in zip(self.outputs, res, strict=True)})

    def _shared_arg(self, name, shared):
        r, c = dict(self.inputs)[name]
        if name not in shared:
            if name in self._defaults:
                return self._defaults[name]
            raise TypeError(f"{self.name}.batch() missing input {name!r}")
        if name == VALVE_MAP:
            return valve_map_vector(shared[name], f"{self.name}.batch(): input {name!r}")
        a = np.asarray(shared[name], dtype=float)
        return np.ascontiguousarray(a.reshape(-1, order="F") if a.ndim == 2 else a.reshape(-1))

    def __repr__(self):
        return f"<birthsim function {self.__doc__}>"


_REAL_PP = ctypes.POINTER(ctypes.POINTER(ctypes.c_double))
_INT = ctypes.c_longlong
_D = ctypes.POINTER(ctypes.c_double)
_L = ctypes.c_long
_V = ctypes.c_void_p

# The hand-written driver of generated/birthsim_sim.h: name -> (argtypes, restype),
# bound once at load time.
DRIVER = {
    "birthsim_hash": ([], ctypes.c_char_p),
    "birthsim_log_width": ([], ctypes.c_int),
    "birthsim_map": ([ctypes.c_void_p, _L, ctypes.c_int, ctypes.POINTER(_L), ctypes.POINTER(_D),
                      ctypes.c_int, ctypes.POINTER(_L), ctypes.POINTER(_D)], ctypes.c_int),
    "birthsim_plant_advance": ([_L, ctypes.c_double, _D, _D, _D, _D, _D], ctypes.c_int),
    "birthsim_simulate": ([ctypes.c_int, _L, _L, ctypes.c_double, _D, _D, _D, _D, _D, _D, _D, _D, _D,
                           _D, _V, _V, _D, ctypes.POINTER(_L)], ctypes.c_int),
    "birthsim_simulate_with": ([ctypes.c_int, ctypes.c_int, _L, _L, ctypes.c_double, _D, _D, _D, _D, _D, _D, _D,
                                _D, _D, _D, _V, _V, _D, ctypes.POINTER(_L)], ctypes.c_int),
    # generated/birthsim_lanes.h: several runs per call (birthsim.batch.lanes)
    "birthsim_lanes_n": ([], ctypes.c_int),
    "birthsim_lanes_isa": ([], ctypes.c_int),
    "birthsim_simulate_lanes": ([ctypes.c_int, ctypes.c_int, _L, _L, ctypes.c_double, *[ctypes.POINTER(_D)] * 10,
                                 ctypes.POINTER(_L), ctypes.POINTER(ctypes.c_int), ctypes.c_int, ctypes.c_int],
                                ctypes.c_int),
    # generated/birthsim_sense.h: the rig's sensors and the loop's estimator (birthsim.sensing)
    "birthsim_sensors_size": ([], ctypes.c_long),
    "birthsim_estimator_size": ([], ctypes.c_long),
    "birthsim_sensors_init": ([_V, _D, ctypes.c_uint64, _D, _D], ctypes.c_int),
    "birthsim_sensors_read": ([_V, _D, _D, _D, _D, _D, _D, ctypes.POINTER(_L)], None),
    "birthsim_rig_tick": ([_V, _D, _L, ctypes.c_double, _D, _D, _D, _D, _D, _D, _D, _D, _D, ctypes.POINTER(_L)],
                          ctypes.c_int),
    "birthsim_tracker_field": ([_V, _D, _D], None),
    "birthsim_sensors_draws": ([_V, _D], ctypes.c_long),
    "birthsim_estimator_reset": ([_V], None),
    "birthsim_tare": ([_V, _V, _D, _D, _D, _L], None),
    "birthsim_estimate": ([_V, _D, _D, _D, ctypes.c_double, _L, ctypes.c_double, _D, _D, _D], ctypes.c_int),
}


def _bind_driver(lib: ctypes.CDLL) -> None:
    for name, (argtypes, restype) in DRIVER.items():
        f = getattr(lib, name)
        f.argtypes, f.restype = argtypes, restype


class _CFunction(_Function):
    """A generated function called through ctypes; signature bound once at load time."""

    def __init__(self, entry, defaults, lib: ctypes.CDLL):
        super().__init__(entry, defaults)
        sym = entry["symbol"]
        self._f = getattr(lib, sym)
        self._f.argtypes = [_REAL_PP, _REAL_PP, ctypes.POINTER(_INT), ctypes.POINTER(ctypes.c_double), ctypes.c_int]
        self._f.restype = ctypes.c_int
        for suffix, res in (("_n_in", _INT), ("_n_out", _INT)):
            getattr(lib, sym + suffix).restype = res
        if lib[sym + "_n_in"]() != len(self.inputs) or lib[sym + "_n_out"]() != len(self.outputs):
            raise StaleLibraryError(f"{sym}: the library's input/output counts differ from the manifest; "
                                    f"run `make codegen`")
        sp = getattr(lib, sym + "_sparsity_in")
        sp.restype, sp.argtypes = ctypes.POINTER(_INT), [_INT]
        spo = getattr(lib, sym + "_sparsity_out")
        spo.restype, spo.argtypes = ctypes.POINTER(_INT), [_INT]
        for i, (name, (r, c)) in enumerate(self.inputs):
            s = sp(i)
            if (s[0], s[1]) != (r, c):
                raise StaleLibraryError(f"{sym}: input {name} is {s[0]}x{s[1]} in the library, {r}x{c} in the manifest")
        for i, (name, (r, c)) in enumerate(self.outputs):
            s = spo(i)
            if (s[0], s[1]) != (r, c):
                raise StaleLibraryError(f"{sym}: output {name} is {s[0]}x{s[1]} in the library, "
                                        f"{r}x{c} in the manifest")
        work = getattr(lib, sym + "_work")
        work.argtypes = [ctypes.POINTER(_INT)] * 4
        sz = [_INT() for _ in range(4)]
        work(*[ctypes.byref(s) for s in sz])
        n_arg, n_res, n_iw, n_w = (max(int(s.value), 1) for s in sz)
        # Buffers allocated once per function; a call copies inputs in and outputs out.
        self._in = [np.zeros(r * c) for _, (r, c) in self.inputs]
        self._out = [np.zeros(r * c) for _, (r, c) in self.outputs]
        self._arg = (ctypes.POINTER(ctypes.c_double) * n_arg)()
        self._res = (ctypes.POINTER(ctypes.c_double) * n_res)()
        for i, a in enumerate(self._in):
            self._arg[i] = a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        for i, a in enumerate(self._out):
            self._res[i] = a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        self._iw = (_INT * n_iw)()
        self._w = (ctypes.c_double * n_w)()
        self._map = lib.birthsim_map
        self._lock = threading.Lock()
        # the valve map (tens of thousands of doubles, checked and contiguous) is passed by
        # pointer, not copied: a controller call per real-time tick stays cheap
        self._by_pointer = [i for i, (name, _) in enumerate(self.inputs) if name == VALVE_MAP]
        self._pointed = {}                  # input index -> the array its pointer points into (kept alive)

    def _point(self, args) -> None:
        for i in self._by_pointer:
            a = args[i]
            if a is not self._pointed.get(i):
                a = np.ascontiguousarray(a, dtype=float)
                self._arg[i] = a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
                self._pointed[i] = a

    def _eval(self, args):
        with self._lock:
            for i, (buf, a) in enumerate(zip(self._in, args, strict=True)):
                if i not in self._by_pointer:
                    buf[:] = a
            self._point(args)
            if self._f(self._arg, self._res, self._iw, self._w, 0):
                raise EvaluationError(f"{self.name}: generated code returned an error")
            return [o.copy() for o in self._out]

    def bare(self, **kwargs):
        """A zero-argument callable that calls the C function on ``kwargs``, with no copies.

        For benchmarks of the foreign-call cost: the inputs are copied into the function's
        buffers once, here; each call of the result is one ctypes call and returns its
        status.  Not thread safe; the next ordinary call overwrites the buffers.
        """
        args = self._args(kwargs)
        for i, (buf, a) in enumerate(zip(self._in, args, strict=True)):
            if i not in self._by_pointer:
                buf[:] = a
        self._point(args)
        f, arg, res, iw, w = self._f, self._arg, self._res, self._iw, self._w
        return lambda: f(arg, res, iw, w, 0)

    def _eval_batch(self, n, flat):
        n_in, n_out = len(self.inputs), len(self.outputs)
        ins = [np.ascontiguousarray(a, dtype=float).reshape(-1) for a, _ in flat]
        outs = [np.zeros(n * r * c) for _, (r, c) in self.outputs]
        in_p = (_D * n_in)(*[a.ctypes.data_as(_D) for a in ins])
        out_p = (_D * n_out)(*[a.ctypes.data_as(_D) for a in outs])
        in_s = (ctypes.c_long * n_in)(*[s for _, s in flat])
        out_s = (ctypes.c_long * n_out)(*[r * c for _, (r, c) in self.outputs])
        if self._map(ctypes.cast(self._f, ctypes.c_void_p), n, n_in, in_s, in_p, n_out, out_s, out_p):
            raise EvaluationError(f"{self.name}: generated code returned an error in a batch")
        return outs


class _CasadiFunction(_Function):
    """The same function evaluated from the symbolic model through CasADi.

    A function that reads a valve map is evaluated with that map's tables built in
    (:func:`birthsim.symbolic.for_map`, cached per map): CasADi's virtual machine copies its
    inputs, and a packed map is tens of thousands of doubles.  Only a batch with a map per
    call goes through the parametric lookup, which reads the map input.
    """

    def __init__(self, entry, defaults, f):
        super().__init__(entry, defaults)
        self._f = f
        names = [n for n, _ in self.inputs]
        self._map_index = names.index(VALVE_MAP) if VALVE_MAP in names else None
        self._baked = (None, None)          # (the map array last used, its function)

    def _split(self, args):
        """(the CasADi function, its inputs' indices into args): the map built in where there is one."""
        i = self._map_index
        if i is None:
            return self._f, list(range(len(args)))
        vector = args[i]
        if vector is not self._baked[0]:
            from . import symbolic
            self._baked = (vector, symbolic.for_map(self.name, vector))
        return self._baked[1], [k for k in range(len(args)) if k != i]

    def _eval(self, args):
        f, keep = self._split(args)
        res = f.call([np.reshape(args[k], self.inputs[k][1], order="F") for k in keep])
        return [np.asarray(o, dtype=float).reshape(-1, order="F") for o in res]

    def _eval_batch(self, n, flat):
        if self._map_index is not None and flat[self._map_index][1] == 0:      # one map for the batch
            f, keep = self._split([a for a, _ in flat])
        else:
            f, keep = self._f, list(range(len(flat)))
        fm = f.map(n)
        args = []
        for k in keep:
            (a, stride), (_, (r, c)) = flat[k], self.inputs[k]
            a = np.asarray(a, float)
            if not stride:                  # shared: CasADi's map repeats an input given once
                args.append(a.reshape(c, r).T)
                continue
            a = a.reshape(n, r * c)
            args.append(a.reshape(n, c, r).transpose(2, 0, 1).reshape(r, n * c) if c > 1 else a.T)
        res = fm.call(args)
        outs = []
        for o, (_, (r, c)) in zip(res, self.outputs, strict=True):
            o = np.asarray(o, float)                       # r x (c n), column blocks per call
            outs.append(o.reshape(r, n, c).transpose(1, 2, 0).reshape(-1) if c > 1 else o.T.reshape(-1))
        return outs


class DriverError(ValueError):
    """A buffer handed to the C driver that does not match the manifest's layouts."""


class Driver:
    """The closed-loop entry points of ``generated/birthsim_sim.h``, typed and checked.

    Every array is checked against the manifest before the call: float64, C-contiguous,
    the layout's length (or rows of it), writeable where C writes.  Return codes are
    those of the header (:data:`STATUS`).
    """

    STATUS = {0: "ok", 1: "diverged", 2: "evaluation failed", 3: "bad arguments",
              4: "no estimate (a tracker pose without inverse kinematics)", 5: "out of the model",
              6: "stopped, friction mode too fast for the imex step"}
    # the plant's integrators, by their C ids (BIRTHSIM_INTEGRATOR_* of birthsim_sim.h)
    INTEGRATORS = {"rk4": 0, "imex": 1}

    def __init__(self, cdll: ctypes.CDLL, manifest: dict):
        self.cdll = cdll
        self._simulate = cdll.birthsim_simulate
        self._simulate_with = cdll.birthsim_simulate_with
        self._advance = cdll.birthsim_plant_advance
        lay = manifest["layouts"]
        self.size = {name: len(v["elements"]) for name, v in lay.items()}
        self.n_params = len(manifest["params"])
        self.controllers = [c["name"] for c in manifest["controllers"]]

    def _check(self, what: str, a, shape, writeable=False):
        if not isinstance(a, np.ndarray) or a.dtype != np.float64:
            raise DriverError(f"{what}: expected a float64 numpy array, got {type(a).__name__} "
                              f"{getattr(a, 'dtype', '')}")
        if not a.flags.c_contiguous:
            raise DriverError(f"{what}: the array must be C-contiguous")
        if writeable and not a.flags.writeable:
            raise DriverError(f"{what}: the array must be writeable (the driver writes it)")
        if a.shape != shape:
            raise DriverError(f"{what}: shape {a.shape}, expected {shape}")
        return a.ctypes.data_as(_D)

    def checked(self, what: str, a, n: int, writeable: bool = False) -> np.ndarray:
        """``a`` itself if it is a float64, C-contiguous vector of length ``n`` (writeable if asked)."""
        self._check(what, a, (n,), writeable)
        return a

    def controller_id(self, name: str) -> int:
        """The C id of a controller (its position in the manifest's controller table)."""
        if name not in self.controllers:
            raise DriverError(f"unknown controller {name!r}; the library has {', '.join(self.controllers)}")
        return self.controllers.index(name)

    def valve_map(self, what: str, value) -> np.ndarray:
        """A packed valve map for C (default: the synthesized map), checked: DriverError otherwise."""
        try:
            return valve_map_vector(_valve.default() if value is None else value, what)
        except (ValueError, _valve_data.ValveMapError) as exc:
            raise DriverError(str(exc)) from None

    def simulate(self, controller: str, n_sub: int, h: float, p_plant, p_ctl, x, xi, ref, sched, fext, log,
                 sensing=None, map_plant=None, map_ctl=None, integrator: str = "rk4"):
        """Run ``len(ref)`` control periods in C; returns (status, periods done).

        ``x`` (state) and ``xi`` (xi) hold the final states on return; ``log`` (at least
        ``len(ref)`` rows of the log layout) receives one row per period.  ``sensing``:
        None (the controller sees the exact state) or ``(cfg, sensors, estimator)``, the
        layout-``sense`` vector and the two C states of :mod:`birthsim.sensing` (byte
        buffers, carried across calls).  ``map_plant``, ``map_ctl``: the valve maps of the
        plant and of the controller (:class:`birthsim.valve_maps.ValveMap`, a path or a packed
        vector; None: the synthesized map).  ``integrator``: the plant's, ``"rk4"``
        (``birthsim_simulate``) or ``"imex"`` (``birthsim_simulate_with``, the linearly implicit
        ``plant_step_imex``; no sensing).
        """
        if integrator not in self.INTEGRATORS:
            raise DriverError(f"integrator {integrator!r}: expected one of {', '.join(self.INTEGRATORS)}")
        n = ref.shape[0] if isinstance(ref, np.ndarray) and ref.ndim == 2 else -1
        s = self.size
        maps = [self._check(w, self.valve_map(w, m), (_valve_data.N,))
                for w, m in (("map_plant", map_plant), ("map_ctl", map_ctl))]
        args = [self._check("p_plant", p_plant, (self.n_params,)), self._check("p_ctl", p_ctl, (self.n_params,)),
                *maps, self._check("x", x, (s["state"],), True), self._check("xi", xi, (s["xi"],), True),
                self._check("ref", ref, (n, s["ref"])), self._check("sched", sched, (n, s["sched"])),
                self._check("fext", fext, (n, s["force"]))]
        if not (isinstance(log, np.ndarray) and log.ndim == 2 and log.shape[0] >= n):
            raise DriverError(f"log: expected at least {n} rows of {s['log']} columns")
        args.append(self._check("log", log[:n] if log.shape[0] > n else log, (n, s["log"]), True))
        if sensing is None:
            sense = [None, None, None]
        else:
            cfg, sens, est = sensing
            sense = [self._check("sense", cfg, (s["sense"],)),
                     *(self._state(nm, b) for nm, b in (("sensors", sens), ("estimator", est)))]
        args[9:9] = sense
        done = ctypes.c_long(0)
        if integrator == "rk4":
            status = self._simulate(self.controller_id(controller), n, int(n_sub), float(h), *args,
                                    ctypes.byref(done))
        else:
            status = self._simulate_with(self.INTEGRATORS[integrator], self.controller_id(controller), n,
                                         int(n_sub), float(h), *args, ctypes.byref(done))
        return int(status), int(done.value)

    def _state(self, what: str, buf):
        """A C state buffer (:mod:`birthsim.sensing`): a writeable uint8 array of the size C asks."""
        n = int(getattr(self.cdll, f"birthsim_{what}_size")())
        if not (isinstance(buf, np.ndarray) and buf.dtype == np.uint8 and buf.flags.c_contiguous
                and buf.flags.writeable and buf.size == n):
            raise DriverError(f"{what}: expected a writeable, contiguous uint8 array of {n} bytes")
        return buf.ctypes.data_as(_V)

    def plant_advance(self, n_sub: int, h: float, p_plant, x, U, fext, map_plant=None) -> int:
        """Advance the plant ``n_sub`` RK4 steps with U (voltages) and fext (force) held; x in/out.

        ``map_plant``: the plant's valve map (None: the synthesized map).
        """
        return self.bind_plant_advance(p_plant, x, U, fext, map_plant)(n_sub, h)

    def bind_plant_advance(self, p_plant, x, U, fext, map_plant=None):
        """Check the buffers once; return ``advance(n_sub, h) -> status`` that uses them.

        For a real-time tick: the checks and pointer conversions are paid once, each call
        is one foreign call.  The buffers must stay alive (and in place) while it is used.
        """
        s = self.size
        vmap = self.valve_map("map_plant", map_plant)
        ptrs = (self._check("p_plant", p_plant, (self.n_params,)), self._check("map_plant", vmap, (_valve_data.N,)),
                self._check("x", x, (s["state"],), True),
                self._check("U", U, (s["voltages"],)), self._check("fext", fext, (s["force"],)))
        f = self._advance

        def advance(n_sub, h, _keep=vmap):      # the map stays alive with the callable
            return int(f(int(n_sub), float(h), *ptrs))
        return advance


class Library:
    """The manifest's functions as attributes; ``functions`` lists their names.

    ``driver`` is the checked closed-loop C driver (:class:`Driver`), None on the CasADi path.
    """

    def __init__(self, manifest: dict, functions: dict, generated: bool, cdll=None, path=None):
        self.manifest = manifest
        self.generated = generated
        self.path = path
        self.driver = Driver(cdll, manifest) if cdll is not None else None
        self._fns = functions
        for name, f in functions.items():
            setattr(self, name, f)

    @property
    def functions(self) -> list[str]:
        return list(self._fns)

    def __repr__(self):
        kind = f"compiled {self.path}" if self.generated else "CasADi (symbolic)"
        return f"<birthsim library, {kind}, {len(self._fns)} functions, hash {self.manifest['content_hash'][:16]}>"


def _check_params(manifest):
    names = [q["name"] for q in manifest["params"]]
    if names != list(_params.NAMES):
        raise StaleLibraryError("the parameter table changed since generation: run `make codegen`")


def check_generated_files(manifest: dict, folder: Path) -> None:
    """Raise StaleLibraryError if a file of ``folder`` differs from the hash the manifest records."""
    files = manifest.get("files")
    if not files:
        raise StaleLibraryError(f"{folder / provenance.MANIFEST_NAME} records no file hashes "
                                f"(an older generator): run `make codegen`")
    for name, digest in files.items():
        path = Path(folder) / name
        if not path.is_file():
            raise StaleLibraryError(f"generated file {path} is missing: run `make codegen`")
        try:
            text = _inputs.read_text(path, _inputs.GENERATED_MAX)
        except _inputs.InputFileError as exc:
            raise StaleLibraryError(f"{exc}: run `make codegen`") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise StaleLibraryError(f"generated file {path} is unreadable ({exc}): run `make codegen`") from None
        if provenance.text_digest(text) != digest:
            raise StaleLibraryError(f"{path} was edited after generation (its hash differs from the "
                                    f"manifest's): run `make codegen`")


def check_fresh(manifest: dict, folder: Path = provenance.GENERATED) -> None:
    """Raise StaleLibraryError if generated/ no longer matches the sources or was edited.

    Two references: the manifest's hash of every generated file (always checked), and,
    where the sources are at hand (a checkout), the content hash of the sources and the
    CasADi version (valve maps are run-time data: no map is part of it).  Without the sources (an installed package) the
    shipped files are checked against the manifest alone, and a debug message says so.
    """
    _check_params(manifest)
    check_generated_files(manifest, folder)
    if not provenance.sources_present():
        log.debug("model sources absent: generated/ checked against its manifest only")
        return
    try:
        import casadi
        version = casadi.__version__
    except ImportError:       # the runtime needs no CasADi: compare with the recorded version
        version = manifest["tools"]["casadi"]
    if provenance.content_hash(version) != manifest["content_hash"]:
        raise StaleLibraryError("generated/ does not match the sources (models/, codegen/, CasADi version): "
                                "run `make codegen`")


def load(generated: bool = True, manifest_path: Path = provenance.MANIFEST, check: bool = True,
         library: Path | None = None) -> Library:
    """The generated functions: compiled (default) or through CasADi (``generated=False``).

    ``manifest_path`` names the generated folder (its ``manifest.json``); ``library`` the
    compiled library (default: ``build/lib/libbirthsim_<hash>.so`` of the manifest's hash).
    """
    manifest = read_manifest(manifest_path)
    try:
        if check:
            check_fresh(manifest, Path(manifest_path).parent)
        if manifest.get("valve_map", {}).get("size") != _valve_data.N:
            raise StaleLibraryError(f"{manifest_path} was generated for another valve-map layout than "
                                    f"birthsim_models.valve_data's: run `make codegen`")
        defaults = _Defaults(_params.defaults())
        if generated:
            path = Path(library) if library is not None else provenance.library_path(manifest["content_hash"])
            if not path.is_file():
                raise StaleLibraryError(f"compiled library {path} not found: run `make codegen`")
            check_library_file(path, manifest)          # before dlopen: a truncated file would crash it
            try:
                lib = ctypes.CDLL(str(path))
                _bind_driver(lib)
            except (OSError, AttributeError) as exc:
                raise StaleLibraryError(f"{path} cannot be loaded as the birthsim library ({exc}): "
                                        f"run `make codegen`") from None
            if lib.birthsim_hash().decode() != manifest["content_hash"]:
                raise StaleLibraryError(f"{path} was built from other sources than generated/: run `make codegen`")
            fns = {e["name"]: _CFunction(e, defaults, lib) for e in manifest["functions"]}
            return Library(manifest, fns, True, cdll=lib, path=path)
        from . import symbolic
        built = symbolic.functions(manifest)
        fns = {e["name"]: _CasadiFunction(e, defaults, built[e["name"]]) for e in manifest["functions"]}
        return Library(manifest, fns, False)
    except (KeyError, TypeError, IndexError, AttributeError) as exc:   # an entry of the manifest malformed
        raise StaleLibraryError(f"{manifest_path} is malformed ({exc.__class__.__name__}: {exc}): "
                                f"run `make codegen`") from None
