"""The package's shape holds: one-way layers (import-linter), no lazy import hooks, no imports hidden in
functions except for optional dependencies, and the capture-code contract covering every capture module."""

from __future__ import annotations

import ast
import pathlib
import subprocess
import sys
import tomllib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("rgbnir_jax", "acquisition", "benchmarks")
# optional dependencies (extras; "onnx" covers onnxruntime), platform-only modules, slow-to-import plotting and
# orbax (only for orbax folders: a third of a second in every command that reads .npz or .pth),
# tensorboardX (it imports torch whenever torch is installed), scipy.spatial (27 MB in every trainer process
# for two LiDAR functions), hardware drivers, and the authors' release (a user's clone, imported by the
# training benchmark from RGBNIR_RELEASE_SRC)
DEFERRED_OK = ("torch", "harvesters", "genicam", "ouster", "jax2onnx", "onnx", "matplotlib", "orbax", "termios", "tty",
               "tensorboardX", "scipy.spatial", "pycolmap", "acquisition.drivers", "acquisition.interactive",
               "net.feature_fusion")


def _sources():
    for package in PACKAGES:
        yield from sorted((REPO / package).rglob("*.py"))


def test_import_linter_contracts_hold():
    pytest.importorskip("importlinter.cli", reason="import-linter is in the test extra")
    # in a process of its own: import-linter reconfigures logging (disabling existing loggers)
    code = (f"import sys; from importlinter.cli import lint_imports; "
            f"sys.exit(lint_imports(config_filename={str(REPO / 'pyproject.toml')!r}, no_cache=True))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]


def test_no_lazy_import_hooks():
    hooks = [str(p.relative_to(REPO)) for p in _sources()
             if any(isinstance(n, ast.FunctionDef) and n.name == "__getattr__" for n in ast.parse(p.read_text()).body)]
    assert not hooks


def test_imports_inside_functions_only_for_optional_dependencies():
    hidden = []
    for path in _sources():
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for inner in ast.walk(node):
                names = ([a.name for a in inner.names] if isinstance(inner, ast.Import)
                         else [inner.module or ""] if isinstance(inner, ast.ImportFrom) else [])
                hidden += [f"{path.relative_to(REPO)}:{inner.lineno} {n}" for n in names
                           if not n.startswith(DEFERRED_OK)]
    assert not hidden


def test_capture_contract_names_every_capture_module():
    contracts = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    forbidden = set(next(c for c in contracts if c["name"].startswith("The library does not depend"))
                    ["forbidden_modules"])
    modules = {f"acquisition.{p.stem}" for p in (REPO / "acquisition").glob("*.py") if p.stem != "__init__"}
    modules |= {f"acquisition.{p.name}" for p in (REPO / "acquisition").iterdir()
                if p.is_dir() and (p / "__init__.py").exists() and p.name != "synthetic"}
    assert modules == forbidden
