"""Acceptance 6: code generation is deterministic.

Regenerating into a temporary folder from the same sources, valve map and CasADi version
gives the same set of files as generated/, each byte-identical (emit.py: no dates, no
absolute paths), and the same manifest.
"""
from __future__ import annotations

import difflib
import json

import pytest

from birthsim_codegen import emit

from conftest import GENERATED


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory):
    out = tmp_path_factory.mktemp("generated")
    manifest = emit.generate(out)
    return out, manifest


def test_same_files(regenerated):
    out, _ = regenerated
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in GENERATED.iterdir())


@pytest.mark.parametrize("name", sorted(p.name for p in GENERATED.iterdir()))
def test_file_is_byte_identical(regenerated, name):
    out, _ = regenerated
    new, old = (out / name).read_bytes(), (GENERATED / name).read_bytes()
    if new != old:
        diff = difflib.unified_diff(old.decode(errors="replace").splitlines(),
                                    new.decode(errors="replace").splitlines(),
                                    "generated/" + name, "regenerated/" + name, n=1, lineterm="")
        pytest.fail(f"{name} differs from a fresh generation (run `make codegen`):\n"
                    + "\n".join(list(diff)[:40]))


def test_returned_manifest_is_the_written_one(regenerated):
    out, manifest = regenerated
    assert json.loads((out / "manifest.json").read_text()) == manifest
    assert manifest == json.loads((GENERATED / "manifest.json").read_text())
