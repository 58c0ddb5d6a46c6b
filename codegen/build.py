"""Compile generated/ into the shared library build/lib/libbirthsim_<hash>.so and its build record
(``<library>.json``: the content hash and the library file's SHA-256, checked by the loader before loading)."""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from . import provenance

# Strict warnings as errors; relaxed only where CasADi's generated code needs it
# (its functions take arguments they do not always read).  -fno-math-errno: the math
# functions need not set errno (nothing reads it: a domain error shows as a NaN, which the
# driver's checks catch), so sqrt is the one instruction instead of a call on the error
# path; every result is the same (IEEE sqrt, the same libm for the rest).
# -O3 and -fno-semantic-interposition: measured on the 60 s disturbance run, 5 % and 6-10 % less time
# (the second lets GCC inline the library's own exported helpers, casadi_sq and casadi_copy, which a
# shared object otherwise calls through the PLT); neither changes a result (no FMA contraction in ISO
# C mode, no reassociation without -ffast-math: tests/test_fast_paths.py and test_lanes.py bit for bit).
# -Wno-psabi: GCC notes on every build that passing the lane kernels' 64-byte vectors by value has had
# another ABI since GCC 4.6; they are static functions of one file, so no ABI boundary is crossed.
CFLAGS = ["-std=c99", "-O3", "-fno-math-errno", "-fPIC", "-fno-semantic-interposition",
          "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wno-unused-parameter", "-Wno-psabi"]


# libmvec: glibc's vector math (the lane kernels of birthsim_lanes.c, x86-64 only); -lm the scalar one
LIBS = (["-lmvec"] if platform.machine().lower() in ("x86_64", "amd64") else []) + ["-lm"]


def compile_kernel(source: Path, include_dir: Path, out: Path, cc: str | None = None) -> Path:
    """Compile one hand-written C file alone into a shared library ``out`` (the valve-map kernels
    the generator declares to CasADi as external functions, :func:`birthsim_codegen.emit.render`)."""
    cc = cc or os.environ.get("CC", "gcc")
    cmd = [cc, *CFLAGS, "-shared", "-I", str(include_dir), "-I", str(Path(source).parent), "-o", str(out),
           str(source), "-lm"]
    subprocess.run(cmd, check=True)
    return Path(out)


def _compile_objects(cc: str, flags: list[str], sources: list[Path], obj_dir: Path) -> list[Path]:
    """Compile each source to an object of ``obj_dir``, as many at once as the machine has cores
    (the lane driver alone is most of a serial build); the objects in the order of ``sources``."""
    objects = [obj_dir / (Path(s).stem + ".o") for s in sources]
    jobs = max(1, min(len(sources), os.cpu_count() or 1))
    with ThreadPoolExecutor(jobs) as ex:
        done = [ex.submit(subprocess.run, [cc, *flags, "-c", "-o", str(o), str(s)], check=True)
                for s, o in zip(sources, objects, strict=True)]
        for d in done:
            d.result()
    return objects


def compile_library(gen_dir: Path, manifest: dict, out: Path | None = None, cc: str | None = None) -> Path:
    """Compile the sources of ``gen_dir`` into the shared library ``out``.

    ``out`` defaults to ``build/lib/libbirthsim_<hash>.so`` (:func:`provenance.library_path`);
    ``cc`` to ``$CC`` or gcc.  Returns the library's path.
    """
    cc = cc or os.environ.get("CC", "gcc")
    out = Path(out) if out is not None else provenance.library_path(manifest["content_hash"])
    out.parent.mkdir(parents=True, exist_ok=True)
    sources = [gen_dir / s for s in manifest["sources"]]
    # Build to a temporary name, then rename: a reader never sees a half-written library.
    fd, tmp = tempfile.mkstemp(dir=out.parent, suffix=".so.tmp")
    os.close(fd)
    try:
        with tempfile.TemporaryDirectory(dir=out.parent) as obj_dir:
            objects = _compile_objects(cc, [*CFLAGS, "-I", str(gen_dir)], sources, Path(obj_dir))
            subprocess.run([cc, *CFLAGS, "-shared", "-o", tmp, *map(str, objects), *LIBS], check=True)
        digest = provenance.file_sha256(Path(tmp))
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    # the build record the loader checks before dlopen (provenance.library_record_path)
    record = provenance.library_record_path(out)
    rec_tmp = record.with_name(record.name + ".tmp")
    rec_tmp.write_text(json.dumps({"format": "birthsim-library", "content_hash": manifest["content_hash"],
                                   "sha256": digest, "bytes": out.stat().st_size}, indent=1) + "\n")
    os.replace(rec_tmp, record)
    return out


# The worked example's DAQ driver, compiled into birthsim-rt as its driver `example-daq`
# (birthsim_rt_drivers.c): the driver a lab writes (my_daq.c), unchanged, its simulated board and the glue
# that opens both from export_setup.py's file.  Not part of generated/: the example's own files.
EXAMPLE_DRIVER = provenance.REPO / "examples" / "rig_driver"
DRIVER_SOURCES = {"birthsim-rt": [EXAMPLE_DRIVER / f for f in ("my_daq.c", "sim_board.c", "rt_driver.c")]}


def compile_program(gen_dir: Path, manifest: dict, name: str, out: Path, cc: str | None = None) -> Path:
    """Compile the program ``name`` of the manifest (``birthsim-rt``, ``birthsim-timer-floor``) into ``out``.

    Its own sources (``manifest["programs"][name]``) with, for ``birthsim-rt``, the library's
    sources a loop links (``manifest["loop_sources"]``: all but the sweeps' lane driver)
    statically (no dlopen, no hash check at run time: the executable is the build), and its
    drivers' sources outside generated/ (:data:`DRIVER_SOURCES`); the library's strict flags,
    without ``-fPIC``.
    """
    cc = cc or os.environ.get("CC", "gcc")
    if name not in manifest.get("programs", {}):
        raise ValueError(f"program {name!r} is not in {gen_dir}/manifest.json: one of "
                         f"{sorted(manifest.get('programs', {}))}")
    own = list(manifest["programs"][name])
    sources = [gen_dir / s for s in own + (list(manifest["loop_sources"]) if name == "birthsim-rt" else [])]
    drivers = DRIVER_SOURCES.get(name, [])
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    flags = [f for f in CFLAGS if f != "-fPIC"]
    fd, tmp = tempfile.mkstemp(dir=out.parent, suffix=".tmp")
    os.close(fd)
    try:
        incl = ["-I", str(gen_dir), *(["-I", str(EXAMPLE_DRIVER)] if drivers else [])]
        subprocess.run([cc, *flags, *incl, "-o", tmp, *map(str, sources + drivers), "-lm"], check=True)
        os.chmod(tmp, 0o755)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def main(argv=None) -> int:
    """``python -m birthsim_codegen.build PROGRAM OUT`` (``make rt``): compile one program of generated/."""
    import argparse
    ap = argparse.ArgumentParser(prog="python -m birthsim_codegen.build", description=main.__doc__)
    ap.add_argument("program")
    ap.add_argument("out", type=Path)
    ap.add_argument("--generated", type=Path, default=provenance.GENERATED)
    a = ap.parse_args(argv)
    manifest = json.loads((a.generated / provenance.MANIFEST_NAME).read_text())
    try:
        print(compile_program(a.generated, manifest, a.program, a.out))
    except (ValueError, subprocess.CalledProcessError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
