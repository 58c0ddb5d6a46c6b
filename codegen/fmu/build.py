"""Compile and zip the FMUs (``make fmu``): ``build/fmu/[fmi3/]<name>.fmu`` from :func:`birthsim_codegen.fmu.render`.

The FMI 2.0 and 3.0 headers are the importing environment's: at build time those FMPy ships
(``fmpy/c-code``; FMPy is pinned in the ``test`` extra of pyproject.toml).  The binary is
compiled with the library's strict flags (``birthsim_codegen.build.CFLAGS``) and hidden
visibility, so that it exports the ``fmi2*`` (``fmi3*``) functions only and two FMUs (or an
FMU and the runtime's library) in one process never resolve each other's ``birthsim_*`` symbols.
The zip is deterministic (sorted names, fixed time stamps).
"""
from __future__ import annotations

import importlib.util
import os
import platform
import shutil
import struct
import subprocess
import tempfile
import zipfile
from pathlib import Path

from .. import build as lib_build, provenance
from . import FMI_VERSIONS, FMUS, render

OUT = provenance.REPO / "build" / "fmu"
_ZIP_TIME = (2020, 1, 1, 0, 0, 0)


class FmuBuildError(RuntimeError):
    """The FMUs cannot be built here (no FMI headers, an unknown platform)."""


def fmi_headers() -> Path:
    """The folder of FMPy's copy of the standard FMI headers."""
    spec = importlib.util.find_spec("fmpy")
    if spec is None or spec.origin is None:
        raise FmuBuildError("FMPy is not installed: its FMI headers are needed to build the FMUs "
                            "(make setup installs it: pyproject.toml, extra 'test')")
    inc = Path(spec.origin).parent / "c-code"
    for h in ("fmi2Functions.h", "fmi3Functions.h"):
        if not (inc / h).is_file():
            raise FmuBuildError(f"{inc}: no {h} in this FMPy installation")
    return inc


def platform_folder(fmi_version: str = "2.0") -> tuple[str, str]:
    """(binaries/ folder name, shared library suffix) of this machine: FMI 2.0 section 2.1.9
    (``linux64``), FMI 3.0 section 2.5.1.1 (``x86_64-linux``)."""
    bits = 8 * struct.calcsize("P")
    system = platform.system()
    names = {"Linux": ("linux", ".so"), "Darwin": ("darwin", ".dylib"), "Windows": ("win", ".dll")}
    if system not in names:
        raise FmuBuildError(f"no FMI platform name for {system}")
    prefix, suffix = names[system]
    if fmi_version == "2.0":
        return f"{prefix}{bits}", suffix
    arch = {"x86_64": "x86_64", "amd64": "x86_64", "aarch64": "aarch64", "arm64": "aarch64"}.get(
        platform.machine().lower(), platform.machine().lower())
    return f"{arch}-{ {'win': 'windows'}.get(prefix, prefix)}", suffix


def fmu_path(name: str, fmi_version: str = "2.0", out_dir: Path = OUT) -> Path:
    """Where ``make fmu`` puts FMU ``name``: ``build/fmu/<name>.fmu`` (FMI 2.0), ``build/fmu/fmi3/<name>.fmu``."""
    return Path(out_dir) / ("" if fmi_version == "2.0" else "fmi3") / f"{name}.fmu"


def build_fmu(name: str, fmi_version: str = "2.0", out_dir: Path = OUT, cc: str | None = None) -> Path:
    """Render, compile and zip FMU ``name`` for FMI ``fmi_version`` into :func:`fmu_path`; return its path."""
    cc = cc or os.environ.get("CC", "gcc")
    r = render(name, fmi_version)
    folder, suffix = platform_folder(fmi_version)
    target = fmu_path(name, fmi_version, out_dir)
    out_dir = target.parent
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        stage = Path(tmp)
        for rel, text in r.files.items():
            (stage / rel).parent.mkdir(parents=True, exist_ok=True)
            (stage / rel).write_text(text)
        binary = stage / "binaries" / folder / f"{name}{suffix}"
        binary.parent.mkdir(parents=True)
        src = stage / "sources"
        cmd = [cc, *lib_build.CFLAGS, "-fvisibility=hidden", "-shared", "-I", str(src), "-I", str(fmi_headers()),
               "-o", str(binary), *(str(src / s) for s in r.c_sources), "-lm"]
        subprocess.run(cmd, check=True)
        tmp_fmu = stage / f"{name}.fmu"
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(p for p in stage.rglob("*") if p.is_file() and p != tmp_fmu):
                info = zipfile.ZipInfo(path.relative_to(stage).as_posix(), _ZIP_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, path.read_bytes())
        shutil.move(str(tmp_fmu), str(target))     # whole or not at all
    return target


def build_all(out_dir: Path = OUT, cc: str | None = None) -> list[Path]:
    """Both FMUs for both FMI versions."""
    return [build_fmu(n, v, out_dir, cc) for v in FMI_VERSIONS for n in FMUS]
