"""The layering of the packages (issue 24, Targets: "Layering, checked by a test").

- ``codegen/`` (``birthsim_codegen``, with ``fmu/`` and ``mcu/``) imports nothing of the runtime
  (``src/birthsim``, the package ``birthsim``): the generator is the only writer of ``generated/`` and
  runs before any library exists;
- ``models/`` (``birthsim_models``) imports nothing of the generator nor of the runtime: the models are
  pure CasADi / SymPy / NumPy, no I/O.

Two checks of each: every module's syntax tree (``ast``: ``import``, ``from ... import``, relative imports
that climb out of the package, ``importlib.import_module`` / ``__import__`` with a literal name), at any
depth (inside functions too); and every module imported in a fresh interpreter with the forbidden
packages made unimportable.  The checker itself is tested on planted violations.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# folder -> (package name, packages it must not import)
LAYERS = {"codegen": ("birthsim_codegen", ("birthsim",)),
          "models": ("birthsim_models", ("birthsim", "birthsim_codegen"))}


def _module_name(folder: str, path: Path) -> str:
    pkg = LAYERS[folder][0]
    rel = path.relative_to(ROOT / folder).with_suffix("").parts
    rel = rel[:-1] if rel[-1] == "__init__" else rel
    return ".".join((pkg, *rel))


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def imported(tree: ast.AST, module: str, package: bool) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``tree``, the module ``module`` (a package if
    ``package``): relative imports resolved against it, literal dynamic imports included."""
    parts = module.split(".") if package else module.split(".")[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                base = node.module or ""
            elif node.level - 1 >= len(parts):
                base = "<above the top package>." + (node.module or "")
            else:
                base = ".".join(parts[:len(parts) - (node.level - 1)] + ([node.module] if node.module else []))
            out.append((node.lineno, base))
            if node.module is None or node.level:
                out += [(node.lineno, f"{base}.{a.name}") for a in node.names]
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else (f.id if isinstance(f, ast.Name) else None)
            if name in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant) \
                    and isinstance(node.args[0].value, str):
                out.append((node.lineno, node.args[0].value))
    return out


def violations(source: str, module: str, package: bool, forbidden) -> list[str]:
    found = []
    for line, name in imported(ast.parse(source), module, package):
        root = name.split(".")[0]
        if root in forbidden or root.startswith("<above"):
            found.append(f"{module}:{line} imports {name}")
    return found


def _modules(folder: str):
    return sorted(p for p in (ROOT / folder).rglob("*.py") if "__pycache__" not in p.parts)


@pytest.mark.parametrize("folder", sorted(LAYERS))
def test_no_forbidden_import_in_the_syntax(folder):
    forbidden = LAYERS[folder][1]
    files = _modules(folder)
    assert len(files) >= 5, files                              # the walk found the package
    found = [v for p in files
             for v in violations(p.read_text(encoding="utf-8"), _module_name(folder, p), _is_package(p), forbidden)]
    assert not found, "\n".join(found)


def test_the_walk_covers_fmu_and_mcu():
    names = {_module_name("codegen", p) for p in _modules("codegen")}
    assert {"birthsim_codegen.fmu", "birthsim_codegen.mcu", "birthsim_codegen.mcu.__main__",
            "birthsim_codegen.registry"} <= names, names


@pytest.mark.parametrize("source, n", [    # n: refused (1) or not (0)
    ("import birthsim", 1),
    ("import birthsim.sim as s", 1),
    ("from birthsim import sim", 1),
    ("from birthsim.rt.config import LoopConfig", 1),
    ("def f():\n    if True:\n        import birthsim\n", 1),
    ("import importlib\nimportlib.import_module('birthsim.sim')", 1),
    ("__import__('birthsim')", 1),
    ("from ... import birthsim", 1),              # climbs out of birthsim_codegen.mcu (a package)
    ("import birthsim_codegen, birthsim_models", 0),
    ("from birthsim_models import params", 0),
    ("from . import build", 0),
    ("from .. import provenance", 0),
    ("import numpy as birthsim", 0),
])
def test_checker_finds_planted_imports(source, n):
    """The checker on planted lines, as a module of codegen/mcu (a package: ``..`` is birthsim_codegen)."""
    assert bool(violations(source, "birthsim_codegen.mcu", True, ("birthsim",))) == bool(n)


def test_checker_models_refuse_the_generator():
    assert violations("from birthsim_codegen import registry", "birthsim_models.robot", False,
                      LAYERS["models"][1])
    assert violations("from .. import x", "birthsim_models.robot", False, LAYERS["models"][1])
    assert not violations("from . import params", "birthsim_models.robot", False, LAYERS["models"][1])


IMPORT_BLOCKED = r"""
import importlib, sys
for name in sys.argv[1].split(","):
    sys.modules[name] = None          # 'import birthsim' (or birthsim_codegen) now raises ImportError
for m in sys.argv[2:]:
    importlib.import_module(m)
print("ok")
"""


@pytest.mark.parametrize("folder", sorted(LAYERS))
def test_every_module_imports_with_the_upper_layers_blocked(folder):
    """Every module of the folder imports in a fresh interpreter in which the packages it must not use
    are unimportable (the ``__main__`` entry points are imported too: they run nothing on import)."""
    mods = [_module_name(folder, p) for p in _modules(folder)]
    out = subprocess.run([sys.executable, "-c", IMPORT_BLOCKED, ",".join(LAYERS[folder][1]), *mods],
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip() == "ok"
