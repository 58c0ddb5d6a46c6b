"""Where generated code comes from: paths and the content hashes that stamp ``generated/``.

A leaf module: it imports nothing of ``birthsim`` nor of the other generator modules,
and needs neither CasADi nor SymPy, so both the generator (which writes the stamps) and
the runtime loader (which checks them) import it without a cycle.

Two hashes, both SHA-256 in hex:

- the **content hash** of everything the C depends on: the model and generator sources
  and the CasADi version (:func:`content_hash`; not the valve map, which is run-time data
  since the map became an input of the generated functions); it names the compiled
  library and is stamped into the C, the header and the manifest;
- the **file hashes** of the emitted files themselves (:func:`file_digests`), recorded in
  the manifest, so that an edited ``generated/birthsim_gen.c`` is refused like a stale
  library even where the sources are not at hand (an installed package);
- the **library's hash**, the SHA-256 of the compiled ``.so``, in its build record
  (:func:`library_record_path`), checked before the library is loaded.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MODELS = REPO / "models"
CODEGEN = REPO / "codegen"
GENERATED = REPO / "generated"
BUILD = REPO / "build" / "lib"
MANIFEST_NAME = "manifest.json"
MANIFEST = GENERATED / MANIFEST_NAME


def source_files() -> list[Path]:
    """The model and generator sources, in a fixed order (empty where they are not installed)."""
    files = sorted(MODELS.glob("*.py")) + sorted(CODEGEN.glob("*.py")) + sorted((CODEGEN / "c").glob("*"))
    return [f for f in files if f.is_file()]


def sources_present() -> bool:
    """Whether the sources the content hash covers are here (a checkout, not an installed wheel)."""
    return MODELS.is_dir() and any(MODELS.glob("*.py"))


def content_hash(casadi_version: str) -> str:
    """SHA-256 over the sources and the CasADi version (hex)."""
    h = hashlib.sha256()
    for f in source_files():
        h.update(str(f.relative_to(REPO)).encode() + b"\0" + f.read_bytes() + b"\0")
    h.update(b"casadi " + casadi_version.encode())
    return h.hexdigest()


def text_digest(text: str) -> str:
    """SHA-256 (hex) of a file's text as the generator writes it (UTF-8)."""
    return hashlib.sha256(text.encode()).hexdigest()


def file_digests(folder: Path, names) -> dict[str, str]:
    """{name: SHA-256 hex} of the files ``names`` in ``folder``, for the manifest."""
    return {n: hashlib.sha256((Path(folder) / n).read_bytes()).hexdigest() for n in sorted(names)}


def library_path(hash_hex: str, build_dir: Path = BUILD) -> Path:
    """The built library is named by its content hash, so a rebuilt library is a new file."""
    return Path(build_dir) / f"libbirthsim_{hash_hex[:16]}.so"


def library_record_path(library: Path) -> Path:
    """The build record next to a compiled library: ``<library>.json`` (content hash and the file's SHA-256).

    The compiled bytes depend on the compiler, so their digest cannot be in the committed
    manifest; the build writes it here, and the loader checks the file against it before
    ``dlopen`` (a truncated or replaced library is refused instead of crashing the process).
    """
    library = Path(library)
    return library.with_name(library.name + ".json")


def file_sha256(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes, read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def repo_relative(path: Path) -> str:
    """``path`` relative to the repository when it is inside it (manifests carry no absolute paths)."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(REPO))
    except ValueError:
        return str(path)
