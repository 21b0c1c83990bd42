"""The package's structure: one-way layers (import-linter contract in .importlinter), no import
circles, and no function-local import between the package's own modules."""

import ast
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.join(ROOT, "spinup_poison")
# Optional dependencies may be imported where they are used, so a plain install needs none of them.
OPTIONAL = {"mpi4py", "stable_baselines3", "ray", "matplotlib"}


def package_files():
    for dirpath, _, files in os.walk(PACKAGE):
        for name in files:
            if name.endswith(".py"):
                yield os.path.join(dirpath, name)


def function_local_imports(path: str):
    """(line, imported module) of every import statement inside a function of the file."""
    tree = ast.parse(open(path).read(), path)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for inner in ast.walk(node):
                if isinstance(inner, ast.Import):
                    found += [(inner.lineno, alias.name) for alias in inner.names]
                elif isinstance(inner, ast.ImportFrom):
                    found.append((inner.lineno, "." * inner.level + (inner.module or "")))
    return found


def test_import_contract():
    exe = shutil.which("lint-imports") or os.path.join(os.path.dirname(sys.executable), "lint-imports")
    if not os.path.exists(exe):
        pytest.fail("lint-imports is missing: pip install -e '.[test]' installs import-linter")
    proc = subprocess.run(
        [exe, "--config", os.path.join(ROOT, ".importlinter")], cwd=ROOT, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 kept, 0 broken" in proc.stdout


def test_no_function_local_imports_but_optional_dependencies():
    bad = []
    for path in package_files():
        lines = open(path).read().splitlines()
        for lineno, module in function_local_imports(path):
            top = module.lstrip(".").split(".")[0]
            if top not in OPTIONAL or module.startswith("."):
                bad.append(f"{os.path.relpath(path, ROOT)}:{lineno} imports {module}")
                continue
            context = " ".join(lines[max(lineno - 3, 0) : lineno])
            if "#" not in context and "optional" not in context.lower():
                bad.append(f"{os.path.relpath(path, ROOT)}:{lineno} imports {module} without saying why")
    assert not bad, "\n".join(bad)


def test_no_import_circles():
    import grimp

    graph = grimp.build_graph("spinup_poison")
    modules = sorted(graph.modules)
    circles = []
    for a in modules:
        for b in graph.find_modules_directly_imported_by(a):
            if a != b and graph.chain_exists(importer=b, imported=a):
                circles.append(" -> ".join(graph.find_shortest_chain(importer=b, imported=a) + (b,)))
    assert not circles, "\n".join(sorted(set(circles))[:10])


def test_the_scan_can_fail(tmp_path):
    # A function-local import of the package itself is found by the scan.
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from spinup_poison.algos import train\n    return train\n")
    assert function_local_imports(str(f)) == [(2, "spinup_poison.algos")]
