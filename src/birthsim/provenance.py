"""Where generated code comes from: the content hash of everything the C depends on.

Used by the code generator (to stamp ``generated/``) and by the loader (to refuse a
library that does not match the sources).  Pure Python; no CasADi.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
MODELS = REPO / "models"
CODEGEN = REPO / "codegen"
GENERATED = REPO / "generated"
BUILD = REPO / "build" / "lib"
MANIFEST = GENERATED / "manifest.json"


def source_files() -> list[Path]:
    """The model and generator sources, in a fixed order."""
    files = sorted(MODELS.glob("*.py")) + sorted(CODEGEN.glob("*.py")) + sorted((CODEGEN / "c").glob("*"))
    return [f for f in files if f.is_file()]


def content_hash(valve_map: Path, casadi_version: str) -> str:
    """SHA-256 over the sources, the valve map file and the CasADi version (hex)."""
    h = hashlib.sha256()
    for f in source_files() + [Path(valve_map)]:
        rel = f.name if f == Path(valve_map) else str(f.relative_to(REPO))
        h.update(rel.encode() + b"\0" + f.read_bytes() + b"\0")
    h.update(b"casadi " + casadi_version.encode())
    return h.hexdigest()


def library_path(hash_hex: str) -> Path:
    """The built library is named by its content hash, so a rebuilt library is a new file."""
    return BUILD / f"libbirthsim_{hash_hex[:16]}.so"
