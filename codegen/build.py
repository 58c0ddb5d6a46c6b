"""Compile generated/ into the shared library build/lib/libbirthsim_<hash>.so and its build record
(``<library>.json``: the content hash and the library file's SHA-256, checked by the loader before loading)."""
from __future__ import annotations

import json
import os
import platform
import subprocess
import tempfile
from pathlib import Path

from . import provenance

# Strict warnings as errors; relaxed only where CasADi's generated code needs it
# (its functions take arguments they do not always read).
CFLAGS = ["-std=c99", "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror", "-pedantic",
          "-Wno-unused-parameter"]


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


def compile_library(gen_dir: Path, manifest: dict, out: Path | None = None, cc: str | None = None) -> Path:
    """Compile the sources of ``gen_dir`` into the shared library ``out``.

    ``out`` defaults to ``build/lib/libbirthsim_<hash>.so`` (:func:`provenance.library_path`);
    ``cc`` to ``$CC`` or gcc.  Returns the library's path.
    """
    cc = cc or os.environ.get("CC", "gcc")
    out = Path(out) if out is not None else provenance.library_path(manifest["content_hash"])
    out.parent.mkdir(parents=True, exist_ok=True)
    sources = [str(gen_dir / s) for s in manifest["sources"]]
    # Build to a temporary name, then rename: a reader never sees a half-written library.
    fd, tmp = tempfile.mkstemp(dir=out.parent, suffix=".so.tmp")
    os.close(fd)
    cmd = [cc, *CFLAGS, "-shared", "-I", str(gen_dir), "-o", tmp, *sources, *LIBS]
    try:
        subprocess.run(cmd, check=True)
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
